"""Harness layer: performance measurements (split by what they measure) and rendered-image
regression statistics with their goldens. Imports the pipeline layer and below."""
