"""Compile the numba kernels once, at set-up (``./run.sh setup`` runs ``python -m
bench.harness.warm_kernels`` after installing), so the first scan or test run does not pay it.

numba caches a compiled kernel beside its source (``cache=True``), one entry per argument types:
the built-in extractors are run here on small frames of every pixel type the bench feeds them
(uint8, uint16, float32, float64), and the exact point-to-triangle distance once. A machine
without numba has nothing to compile: the numpy forms run and this does nothing.
"""

from __future__ import annotations

import time

import numpy as np


def warm() -> float:
    """Run every compiled path once; returns the seconds it took."""
    from bench.model import line_frames
    from extractors import registry

    t0 = time.perf_counter()
    base = line_frames.gaussian_line(np.full(64, 20.0), 2.0, height=48, amplitude=150.0, background=20.0)
    frames = [
        np.clip(np.rint(base), 0, 255).astype(np.uint8),
        np.clip(np.rint(base * 16), 0, 4095).astype(np.uint16),
        base.astype(np.float32),
        base.astype(np.float64),
    ]
    for name in registry.available():
        extractor = registry.load(name)
        for frame in frames:
            extractor.extract(frame)
    from bench.metrics import scan_truth

    triangle = (np.array([[0.0, 0, 0], [10, 0, 0], [0, 10, 0]]), np.array([[0, 1, 2]]))
    distances = scan_truth.CloudToMesh([triangle], [])
    distances.add(np.array([[1.0, 1.0, 1.0]]), 0.0)
    distances.summary()
    return time.perf_counter() - t0


if __name__ == "__main__":
    print(f"laserbench setup: numba kernels compiled in {warm():.1f} s")
