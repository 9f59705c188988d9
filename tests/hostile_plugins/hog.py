"""Allocates far too much memory."""

import numpy as np


def extract_50gb(image):
    block = bytearray(50 * 2**30)
    return np.zeros(image.shape[1]) + len(block)


def extract_1gib(image):
    # 1 GiB is harmless on the test machine, so only the runner's memory limit makes this fail.
    block = np.ones(2**30, dtype=np.uint8)
    return np.zeros(image.shape[1]) + float(block[0])
