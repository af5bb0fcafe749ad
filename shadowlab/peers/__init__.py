"""Independent peer renderers used by tests and benchmarks to cross-check shadowlab."""
