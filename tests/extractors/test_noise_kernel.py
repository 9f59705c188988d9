"""The compiled noise median of the auto threshold against numpy's partition: the same value."""

from __future__ import annotations

import numpy as np
import pytest

from extractors import columns, kernels

pytestmark = pytest.mark.skipif(not kernels.HAVE_NUMBA, reason="numba not installed")


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_noise_sigma_matches_numpy(dtype, monkeypatch):
    rng = np.random.default_rng(3)
    top = np.iinfo(dtype).max + 1
    for t in range(100):
        a = rng.integers(0, top, (int(rng.integers(1, 70)), int(rng.integers(1, 50)))).astype(dtype)
        if t % 3 == 0:
            a //= 37  # many equal differences: ties at the median
        fast = columns.estimate_noise_sigma(a)
        with monkeypatch.context() as m:
            m.setattr(kernels, "HAVE_NUMBA", False)
            assert columns.estimate_noise_sigma(a) == fast
