"""Benchmarks (``make bench``; ``bench/README.md`` lists them): each prints figures and asserts nothing; never a timed test."""
