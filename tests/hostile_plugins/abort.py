"""Aborts the process (SIGABRT)."""

import os


def extract(image):
    os.abort()
