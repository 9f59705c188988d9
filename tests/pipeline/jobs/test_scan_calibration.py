"""``scan --calibration``: the scan records its calibration error budget (fitted vs true map)."""

from __future__ import annotations

import numpy as np
import pytest

from bench.model.calibration import Calibration
from bench.pipeline.jobs.scan import run_scan
from bench.render import radiance as render
from bench.render import scene

#: The fitted map reads every height this much too high, mm.
SHIFT_MM = 0.2


def test_the_budget_separates_the_calibration_from_the_extractor(variant, tmp_path):
    source = scene.resolve("profile_target")
    loaded = scene.load(source, variant=variant)
    true = render.laser_plane_calibration(loaded.camera, loaded.lasers[0])
    shift = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, SHIFT_MM], [0.0, 0.0, 1.0]])
    fitted = Calibration(H=shift @ np.asarray(true.H))  # height' = height + SHIFT_MM
    plain = run_scan(source, frames=3, step_mm=20.0, extractor="gaussian", cache_root=tmp_path)
    assert "calibration_budget" not in plain.scores
    result = run_scan(
        source, frames=3, step_mm=20.0, extractor="gaussian", cache_root=tmp_path, calibration=fitted
    )
    b = result.scores["calibration_budget"]
    assert b["pixels"] > 500
    assert b["fitted"]["bias_mm"] - b["true"]["bias_mm"] == pytest.approx(SHIFT_MM, abs=0.01)
    assert b["map_rms_mm"] == pytest.approx(SHIFT_MM, abs=0.01)
    # The true map's numbers are those of the plain scan's native grid.
    assert b["true"]["mean_abs_mm"] == pytest.approx(plain.scores["mean_abs_mm"], rel=0.2)
