"""Benchmark cases and the suite runner (python benchmarks/run.py)."""
