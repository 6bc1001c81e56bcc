"""Benchmarks behind `ocp-preview bench` (tables printed, JSON written)."""
