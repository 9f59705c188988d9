"""The calibration's share of a scan's error: the same rows through the fitted and the true map."""

from __future__ import annotations

import numpy as np
import pytest

from bench.metrics.calibration_budget import budget


def test_a_biased_fitted_map_adds_its_bias_and_the_true_map_adds_nothing():
    rng = np.random.default_rng(0)
    truth = np.tile(np.linspace(0.0, 20.0, 50), (8, 1))
    true_map = truth + rng.normal(0.0, 0.01, truth.shape)  # the extractor's own error
    fitted = true_map + 0.1  # the fitted calibration reads 0.1 mm high
    truth[0, 0] = np.nan  # no truth: not compared
    edge = np.zeros(truth.shape, bool)
    edge[1, :5] = True  # step edges left out
    b = budget(fitted, true_map, truth, edge)
    assert b["pixels"] == truth.size - 1 - 5
    assert b["fitted"]["bias_mm"] == pytest.approx(0.1, abs=0.002)
    assert abs(b["true"]["bias_mm"]) < 0.002
    assert b["difference"]["mean_abs_mm"] == pytest.approx(0.1 - b["true"]["mean_abs_mm"], abs=0.003)
    assert b["map_rms_mm"] == pytest.approx(0.1)


def test_nothing_to_compare_gives_nones():
    nan = np.full((2, 3), np.nan)
    b = budget(nan, nan, nan)
    assert b["pixels"] == 0 and b["fitted"]["mean_abs_mm"] is None and b["difference"]["p95_abs_mm"] is None
