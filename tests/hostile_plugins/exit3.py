"""Exits the worker with status 3 without unwinding (no answer is ever sent)."""

import os


def extract(image):
    os._exit(3)
