"""Thin command-line entry points (Hydra apps); the work happens in the library."""
