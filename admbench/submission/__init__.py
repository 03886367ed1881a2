"""Benchmark submission files: writers, validators and local scoring."""
