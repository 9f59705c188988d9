"""bench/pipeline/frames."""
