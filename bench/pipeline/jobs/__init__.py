"""bench/pipeline/jobs."""
