"""Raises a plain Python exception."""


def _inner(width):
    raise ValueError(f"fixture refuses a frame {width} px wide")


def extract(image):
    _inner(image.shape[1])
