"""bench/pipeline/experiments."""
