"""Benchmarks: speed and learning measured side by side, never asserted in timed tests."""
