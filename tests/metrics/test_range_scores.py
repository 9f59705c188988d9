"""Tests of bench.metrics.range_scores: a range image scored against the truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.metrics.range_scores import compare
from bench.metrics.rangeimage import RangeImage


def test_compare_counts_and_errors_on_synthetic_scan():
    truth = np.array([[1.0, 2.0, np.nan, 4.0], [np.nan, np.nan, 3.0, 5.0]])
    measured = np.array([[1.5, 1.0, 7.0, np.nan], [np.nan, 2.0, 3.0, 5.0]])
    s = compare(measured, truth)
    # valid in both: (0,0) +0.5, (0,1) -1.0, (1,2) 0, (1,3) 0
    assert s["valid_both"] == 4 and s["truth_valid"] == 5 and s["pixels"] == 8
    assert s["mean_abs_mm"] == pytest.approx(1.5 / 4)
    assert s["bias_mm"] == pytest.approx(-0.5 / 4)
    assert s["rms_mm"] == pytest.approx(math.sqrt(1.25 / 4))
    assert s["max_abs_mm"] == 1.0
    assert s["true_holes"] == 3  # (0,2), (1,0), (1,1)
    assert s["false_holes"] == 1  # (0,3)
    assert s["filled_holes"] == 2  # (0,2), (1,1)
    assert s["coverage"] == pytest.approx(4 / 5)
    assert s["false_hole_rate"] == pytest.approx(1 / 5)
    assert s["filled_hole_rate"] == pytest.approx(2 / 3)


def test_compare_range_image_includes_quantisation_only():
    rng = np.random.default_rng(5)
    truth = 5.0 + rng.normal(0, 0.05, (23, 31)) + 0.3 * np.arange(31)
    truth[rng.random(truth.shape) < 0.15] = np.nan
    image = RangeImage.from_heights(
        truth, resolution_z=0.01, resolution_x=1.0, offset_x=0.0, resolution_y=1.0, offset_y=0.0
    )
    s = compare(image, truth)
    assert s["false_holes"] == 0 and s["filled_holes"] == 0
    assert s["valid_both"] == s["truth_valid"] == int((~np.isnan(truth)).sum())
    assert 0 < s["max_abs_mm"] <= 0.005 + 1e-9
    assert abs(s["bias_mm"]) < 0.001


def test_compare_nothing_in_common_and_shape_mismatch():
    s = compare(np.full((2, 2), np.nan), np.ones((2, 2)))
    assert math.isnan(s["mean_abs_mm"]) and s["false_holes"] == 4 and s["coverage"] == 0.0
    assert math.isnan(s["filled_hole_rate"])  # no true holes
    with pytest.raises(ValueError, match="differs from truth_heights"):
        compare(np.ones((2, 3)), np.ones((3, 2)))
