"""Benchmarks: figures and ratios against the bare dependency, printed, never asserted."""
