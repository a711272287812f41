"""camnet benchmarks: run by hand or by `make bench`; each prints medians and ratios."""
