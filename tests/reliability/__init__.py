"""Reliability tests (issue 8): bad input, faults, determinism, soak, fuzzing.

See docs/RELIABILITY.md for what is covered, the behaviour table and the figures.
"""
