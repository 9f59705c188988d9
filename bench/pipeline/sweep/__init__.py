"""bench/pipeline/sweep."""
