"""Benchmarks of the motion generator on public data (the LASA handwriting data set)."""
