"""Prints to stdout and stderr, then behaves."""

import sys

from tests.hostile_plugins.good import centroid_rows


def extract(image):
    print(f"chatty saw a frame of shape {image.shape}")
    print("chatty warning on stderr", file=sys.stderr)
    return centroid_rows(image)
