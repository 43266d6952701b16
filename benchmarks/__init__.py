"""Benchmarks: ``python -m benchmarks [--json] [NAME...]`` from the repository root."""
