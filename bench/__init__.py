"""Benchmarks: they print figures (cost per operation, rates); they are not unit tests."""
