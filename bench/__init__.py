"""Benchmarks (``make bench``): speed figures as medians and ratios measured in one run."""
