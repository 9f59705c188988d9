"""Tests of bench.pipeline.experiments: segments + heights, repeatability, exposure sweep (textbook frame)."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from bench.metrics.score import SCORE_COLUMNS
from bench.model.truthtable import TruthTable
from bench.pipeline.experiments.catalog import (
    EXPERIMENTS,
    EXPOSURE_COLUMNS,
    HEIGHT_COLUMNS,
    REPEATABILITY_COLUMNS,
    exposure_summary,
    find_objects,
    flat_columns,
    run_experiment,
    run_experiment_tables,
)
from bench.pipeline.frames.frame import Frame, produce_frame
from bench.render import scene

NAMES = ["cog", "max"]


@pytest.fixture(scope="module")
def frame() -> Frame:
    return produce_frame(scene.resolve("textbook_profile"), seed=0)


def read_csv(path):
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        return tuple(reader.fieldnames), list(reader)


def truth_only_frame(truth: TruthTable) -> Frame:
    """A Frame carrying only a truth table (enough for the object finder)."""
    return Frame(None, None, None, truth, None, None, {"scene": "synthetic"})


# ----------------------------------------------------------------------------------- dispatch


def test_unknown_experiment_lists_the_known_ones(frame, tmp_path):
    with pytest.raises(
        ValueError, match="unknown experiment 'nope'; known: segments, repeatability, exposure"
    ):
        run_experiment("nope", frame, NAMES, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    assert EXPERIMENTS == ("segments", "repeatability", "exposure")


def test_unknown_option_and_bad_names_are_value_errors(frame, tmp_path):
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['n_sedes'\]"):
        run_experiment("repeatability", frame, NAMES, tmp_path, n_sedes=3)
    with pytest.raises(ValueError, match="names must be a non-empty list"):
        run_experiment("segments", frame, [], tmp_path)
    with pytest.raises(ValueError, match="frame must be a bench.pipeline.frames.frame.Frame"):
        run_experiment("segments", "frame.png", NAMES, tmp_path)


# ----------------------------------------------------------------------------------- segments


def test_segments_scores_and_heights(frame, tmp_path):
    tables = run_experiment_tables("segments", frame, NAMES, tmp_path)
    header, rows = read_csv(tmp_path / "segments.csv")
    assert header == SCORE_COLUMNS
    assert [(r["extractor"], r["segment"]) for r in rows] == [
        (n, s) for n in NAMES for s in ("normal", "saturated", "shadowed")
    ]
    assert len(tables["segments"]) == 3 * len(NAMES)
    cog_normal = next(r for r in tables["segments"] if r["extractor"] == "cog" and r["segment"] == "normal")
    assert cog_normal["n"] == 554 and cog_normal["mean_abs_px"] < 0.2

    header, rows = read_csv(tmp_path / "segments_heights.csv")
    assert header == HEIGHT_COLUMNS
    by = {(r["extractor"], r["feature"]): r for r in rows}
    assert set(by) == {
        (n, f) for n in NAMES for f in ("prism_apex", "prism_apex_pm2", "bump_top", "bump_top_pm2")
    }
    apex, bump = by[("cog", "prism_apex")], by[("cog", "bump_top")]
    assert int(apex["col"]) == 220 and float(apex["true_height_mm"]) == pytest.approx(50.0, abs=1e-9)
    assert int(bump["col"]) == 460 and float(bump["true_height_mm"]) == pytest.approx(30.0, abs=1e-9)
    # Mean over ±2 columns of the prism's apex: 50 mm minus the slope (50/80 mm per column) on average.
    assert float(by[("cog", "prism_apex_pm2")]["true_height_mm"]) == pytest.approx(
        50 - 1.2 * 50 / 80, abs=1e-9
    )
    for key in (("cog", "prism_apex"), ("cog", "bump_top"), ("cog", "bump_top_pm2")):
        r = by[key]
        err = float(r["measured_height_mm"]) - float(r["true_height_mm"])
        assert float(r["error_mm"]) == pytest.approx(err, abs=1e-9)
        assert abs(err) < 0.5
    md = (tmp_path / "segments.md").read_text()
    assert "| extractor | feature | col |" in md and "prism_apex at column 220" in md


def test_find_objects_ignores_shadow_gaps_and_sorts_by_height():
    # Belt 0 mm, object A (cols 2-8, peak 40 at col 5, shadow over cols 6-7), belt, object B (20 mm).
    heights = np.array([0, 0, 10, 30, 35, 40, 0, 0, 12, 0, 0, 15, 20, 15, 0], dtype=float)
    state = np.array(["valid"] * heights.size, dtype="<U12")
    state[6:8] = "laser_shadow"
    rows = 100.0 - heights
    rows[6:8] = np.nan
    truth = TruthTable.from_columns(rows, np.where(state == "valid", heights, np.nan), state)
    objects = find_objects(truth_only_frame(truth))
    assert objects == [(2, 8, 5), (11, 13, 12)]


# ------------------------------------------------------------------------------ repeatability


def test_flat_columns_are_on_the_belt_and_spread(frame):
    cols = flat_columns(frame, 40)
    assert cols.size == 40 and np.all(np.diff(cols) > 0)
    _, heights = frame.truth.valid_crossings()
    assert np.all(np.abs(heights[cols, 0]) < 0.5)
    assert frame.truth.segment_masks()["normal"][cols].all()
    assert cols[-1] - cols[0] > 0.6 * frame.truth.width  # both sides of the image


def test_repeatability_std_falls_with_peak(frame, tmp_path):
    rows = run_experiment("repeatability", frame, NAMES, tmp_path, n_seeds=8, n_columns=20)
    header, csv_rows = read_csv(tmp_path / "repeatability.csv")
    assert header == REPEATABILITY_COLUMNS
    assert len(csv_rows) == len(rows) == 2 * 2 * len(NAMES)
    by = {(r["extractor"], r["peak"]): r for r in rows if r["speckle"] == "frozen"}
    fresh = {(r["extractor"], r["peak"]): r for r in rows if r["speckle"] == "fresh"}
    assert set(by) == set(fresh) == {(n, p) for n in NAMES for p in (220.0, 100.0)}
    for r in rows:
        assert r["n_columns"] == 20 and r["n_seeds"] == 8
        assert r["detect_rate"] == 1.0
        # Scaled on the noise- and speckle-free peak; speckle lifts the column maxima as read a little.
        assert r["peak"] - 3 <= r["measured_peak"] <= 1.1 * r["peak"]
        # Textbook calibration is linear, 1.25 mm per px: heights' std is exactly 1.25 x the rows'.
        assert r["std_mm"] == pytest.approx(1.25 * r["std_px"], rel=1e-9)
    # SNR: more light, less jitter (frozen speckle: shot and read noise only).
    assert by[("cog", 220.0)]["std_px"] < 0.8 * by[("cog", 100.0)]["std_px"]
    assert 0.003 < by[("cog", 220.0)]["std_px"] < 0.1
    # Fresh speckle (redrawn per seed, the textbook's protocol) adds to the jitter at every peak.
    for key in by:
        assert fresh[key]["std_px"] > by[key]["std_px"]
    assert fresh[("cog", 220.0)]["std_px"] < fresh[("cog", 100.0)]["std_px"]
    md = (tmp_path / "repeatability.md").read_text()
    assert "8 sensor-noise seeds" in md and "| extractor | speckle | peak | std_px |" in md
    assert "correlation length" in md  # which mode to quote when


def test_repeatability_runs_one_speckle_mode_on_request(frame, tmp_path):
    rows = run_experiment(
        "repeatability", frame, ["cog"], tmp_path, n_seeds=2, n_columns=5, peaks=(220.0,), speckle="frozen"
    )
    assert [r["speckle"] for r in rows] == ["frozen"]
    with pytest.raises(ValueError, match="speckle must be among fresh, frozen"):
        run_experiment("repeatability", frame, ["cog"], tmp_path, n_seeds=2, speckle=("moving",))


def test_repeatability_rejects_unreachable_peaks(frame, tmp_path):
    with pytest.raises(ValueError, match="between the background peak"):
        run_experiment("repeatability", frame, ["cog"], tmp_path, n_seeds=2, n_columns=5, peaks=(300.0,))
    with pytest.raises(ValueError, match="between the background peak"):
        run_experiment("repeatability", frame, ["cog"], tmp_path, n_seeds=2, n_columns=5, peaks=(10.0,))
    with pytest.raises(ValueError, match="n_seeds must be an int >= 2"):
        run_experiment("repeatability", frame, ["cog"], tmp_path, n_seeds=1)


# ----------------------------------------------------------------------------------- exposure


def test_exposure_sweep_saturates_monotonically(frame, tmp_path):
    factors = [0.1, 0.3, 0.8, 1.0, 1.5, 4.0, 10.0]
    rows = run_experiment("exposure", frame, NAMES, tmp_path, factors=factors, n_seeds=1)
    header, csv_rows = read_csv(tmp_path / "exposure.csv")
    assert header == EXPOSURE_COLUMNS
    assert len(csv_rows) == len(factors) * len(NAMES)
    cog = [r for r in rows if r["extractor"] == "cog"]
    assert [r["exposure_factor"] for r in cog] == factors
    sat = np.array([r["saturated_fraction"] for r in cog])
    peak = np.array([r["peak_counts"] for r in cog])
    assert np.all(np.diff(sat) >= 0) and sat[0] == 0.0 and sat[-1] == 1.0
    # At the frame's own exposure the truth's normal columns are unsaturated by definition.
    assert sat[factors.index(1.0)] == 0.0 and sat[factors.index(1.5)] > 0.5
    assert np.all(np.diff(peak) >= 0) and peak[-1] == 255.0
    # The scene's 220-count peak scales with the light: 0.1x gives ~ 0.1 x 220 counts.
    assert cog[0]["peak_counts"] == pytest.approx(22.0, abs=1.5)
    for r in cog[:3]:
        assert r["valid_rate"] == 1.0 and r["mean_abs_px"] < 0.3
        assert r["rms_px"] >= r["mean_abs_px"] >= abs(r["bias_px"])
    md = (tmp_path / "exposure.md").read_text()
    assert "just not clipping" in md and "**1×**" in md and "- cog:" in md


def test_exposure_summary_picks_factors():
    def row(name, f, sat, err, rate=1.0):
        return {
            "extractor": name,
            "exposure_factor": f,
            "saturated_fraction": sat,
            "mean_abs_px": err,
            "valid_rate": rate,
        }

    rows = [
        row("a", 0.5, 0.0, 0.3),
        row("a", 1.0, 0.005, 0.2),
        row("a", 2.0, 0.5, 0.01, rate=0.5),  # best error but reports too few columns
        row("b", 0.5, 0.0, math.nan, rate=0.0),
        row("b", 1.0, 0.005, math.nan, rate=0.0),
        row("b", 2.0, 0.5, math.nan, rate=0.0),
    ]
    just, best = exposure_summary(rows)
    assert just == 1.0
    assert best == {"a": 1.0, "b": None}
