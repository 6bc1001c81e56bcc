"""Benchmarks (run from the repository root: ``python -m benchmarks.wbc_bench``)."""
