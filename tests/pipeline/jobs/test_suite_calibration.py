"""``laserbench run --calibration``: heights, x_mm and mm scores through a fitted map, recorded."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from tests.helpers.cli import laserbench_inprocess

#: A height offset the shifted calibration adds to every point, mm.
SHIFT_MM = 0.05


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The analytic textbook scene run twice: with its own map and with that map shifted up."""
    tmp = tmp_path_factory.mktemp("runcal")
    base = tmp / "true"
    rc, _, err = laserbench_inprocess(
        "run", "textbook_profile", "--extractors", "cog", "--out", base, "--no-report"
    )
    assert rc == 0, err
    cal = json.loads((base / "textbook_profile" / "calibration.json").read_text())
    cal["H"][1][2] += SHIFT_MM  # height = -1.25 row + 450 + shift: every height SHIFT_MM higher
    cal_file = tmp / "fitted.json"
    cal_file.write_text(json.dumps(cal))
    fitted = tmp / "fitted"
    rc, _, err = laserbench_inprocess(
        "run",
        "textbook_profile",
        "--extractors",
        "cog",
        "--calibration",
        cal_file,
        "--out",
        fitted,
        "--no-report",
    )
    assert rc == 0, err
    return base / "textbook_profile", fitted / "textbook_profile", cal_file


def test_heights_and_scores_use_the_fitted_map(runs):
    base, fitted, _ = runs
    h0 = np.array([float(r["height_mm"]) for r in _rows(base / "rows.csv") if r["height_mm"]])
    h1 = np.array([float(r["height_mm"]) for r in _rows(fitted / "rows.csv") if r["height_mm"]])
    np.testing.assert_allclose(h1 - h0, SHIFT_MM, atol=1e-9)
    s0 = {r["segment"]: float(r["bias_mm"]) for r in _rows(base / "scores.csv") if r["bias_mm"]}
    s1 = {r["segment"]: float(r["bias_mm"]) for r in _rows(fitted / "scores.csv") if r["bias_mm"]}
    assert s1["normal"] - s0["normal"] == pytest.approx(SHIFT_MM, abs=1e-6)
    # The pixel scores do not depend on the calibration.
    px0 = [r["mean_abs_px"] for r in _rows(base / "scores.csv")]
    assert px0 == [r["mean_abs_px"] for r in _rows(fitted / "scores.csv")]


def test_the_calibration_used_is_recorded(runs):
    base, fitted, cal_file = runs
    assert json.loads((base / "scores.json").read_text())["calibration"] == {"source": "scene", "file": None}
    rec = json.loads((fitted / "scores.json").read_text())["calibration"]
    assert rec["source"] == "file" and rec["file"] == str(cal_file)


def test_a_bad_calibration_file_fails_in_one_line(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"nope": 1}')
    rc, _, err = laserbench_inprocess(
        "run", "textbook_profile", "--extractors", "cog", "--calibration", bad, "--out", tmp_path / "o"
    )
    assert rc == 2 and "Traceback" not in err and "bad.json" in err
