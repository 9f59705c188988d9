"""Segfaults (SIGSEGV) by reading address 0; appends a line to $LASERBENCH_TEST_MARK first."""

import ctypes
import os


def extract(image):
    mark = os.environ.get("LASERBENCH_TEST_MARK")
    if mark:
        with open(mark, "a") as fh:
            fh.write("segfault ran\n")
    return ctypes.string_at(0)
