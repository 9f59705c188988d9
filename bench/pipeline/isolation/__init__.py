"""bench/pipeline/isolation."""
