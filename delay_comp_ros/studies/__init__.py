"""Studies: the paper's tables, delay mismatch, benchmarks, and their plots."""
