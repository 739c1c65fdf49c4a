"""Benchmarks: scripts that print figures (``python bench/<name>.py``; ``make bench`` runs the
main ones), with :mod:`timing`'s interleaved rounds and intervals, and the Monodepth2 restatement
(``monodepth2_ref``) that the tests use as their oracle. Asserts nothing; never a timed test."""
