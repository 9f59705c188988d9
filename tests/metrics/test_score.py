"""Tests of bench.model.truthtable (truth file, segments) and bench.metrics.score (per-segment metrics)."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from bench.metrics.score import (
    SCORE_COLUMNS,
    read_scores,
    score_line,
    scores_markdown,
    write_scores,
)
from bench.model.calibration import Calibration
from bench.model.truthtable import HEADER, TruthTable

CAL = Calibration.linear(col0=0.0, mm_per_col=0.5, row0=100.0, px_per_mm=2.0)  # h = (100 - row) / 2


def synthetic_truth() -> TruthTable:
    """10 columns: 0-3 normal, 4-5 saturated, 6-7 shadowed (shadow, occluded), 8 no_target,
    9 two valid crossings (rows 40 and 60)."""
    rows = [50.0, 50.5, 51.0, 51.5, 60.0, 60.25, 70.0, np.nan, np.nan, 40.0, 60.0]
    cols = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9]
    state = ["valid"] * 6 + ["laser_shadow", "camera_occluded", "no_target", "valid", "valid"]
    saturated = [0, 0, 0, 0, 1, 1, 0, 0, 0, 0, 0]
    rows = np.asarray(rows)
    return TruthTable(
        cols=np.asarray(cols),
        rows=rows,
        height_mm=(100.0 - rows) / 2.0,
        state=np.asarray(state),
        saturated=saturated,
    )


def by_segment(rows):
    return {r["segment"]: r for r in rows}


# ------------------------------------------------------------------------------------- truth table


def test_truth_segments_and_width():
    t = synthetic_truth()
    assert t.width == 10
    assert list(t.column_segments()) == ["normal"] * 4 + ["saturated"] * 2 + ["shadowed"] * 2 + ["", "normal"]
    masks = t.segment_masks()
    assert sum(m.astype(int) for m in masks.values()).max() == 1  # disjoint
    rows, heights = t.valid_crossings()
    assert rows.shape == (10, 2)
    np.testing.assert_array_equal(rows[9], [40.0, 60.0])
    assert np.isnan(rows[6]).all() and np.isnan(rows[0, 1])
    assert heights[9, 0] == 30.0


def test_truth_csv_round_trip(tmp_path):
    t = synthetic_truth()
    path = t.write(tmp_path / "truth.csv")
    with open(path, newline="") as f:
        lines = list(csv.reader(f))
    assert tuple(lines[0]) == HEADER
    assert lines[9] == ["8", "", "", "no_target", "0"]
    assert lines[5] == ["4", "60.0", "20.0", "valid", "1"]
    back = TruthTable.read(path)
    for field in ("cols", "rows", "height_mm", "state", "saturated"):
        np.testing.assert_array_equal(getattr(back, field), getattr(t, field))


def test_truth_read_accepts_nan_text_and_rejects_bad_header(tmp_path):
    p = tmp_path / "truth.csv"
    p.write_text("col,row,height_mm,state,saturated\n0,nan,nan,no_target,0\n1,3.5,1.25,valid,1\n")
    t = TruthTable.read(p)
    assert np.isnan(t.rows[0]) and t.saturated[1] and t.width == 2
    p.write_text("col,row,height,state,saturated\n0,1,1,valid,0\n")
    with pytest.raises(ValueError, match="header"):
        TruthTable.read(p)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"state": ["valid", "bogus"]}, "unknown value 'bogus'"),
        ({"cols": [0, 2]}, r"runs to column 2 \(first missing: 1\)"),
        ({"rows": [1.0, np.nan]}, "finite row"),
        ({"saturated": [0, 2]}, "saturated"),
        ({"rows": [1.0]}, "rows has shape"),
    ],
)
def test_truth_validation(kwargs, match):
    base = {
        "cols": [0, 1],
        "rows": [1.0, 2.0],
        "height_mm": [0.0, 0.0],
        "state": ["valid", "valid"],
        "saturated": [0, 0],
    }
    base.update(kwargs)
    with pytest.raises(ValueError, match=match):
        TruthTable(**base)


# ------------------------------------------------------------------------------------------ scores


def test_score_errors_per_segment():
    t = synthetic_truth()
    # errors: normal cols 0-3: +0.2, -0.2, +0.6, missing; col 9 extracts 58 -> nearest crossing 60 -> -2
    line = np.array([50.2, 50.3, 51.6, np.nan, 61.0, 60.25, np.nan, 75.0, 10.0, 58.0])
    rows = score_line(t, line, CAL, scene="s", extractor="e", status="ok", ms_per_frame=1.5)
    assert [r["segment"] for r in rows] == ["normal", "saturated", "shadowed"]
    assert all(tuple(r) == SCORE_COLUMNS for r in rows)
    seg = by_segment(rows)

    err = np.array([0.2, -0.2, 0.6, -2.0])
    normal = seg["normal"]
    assert normal["n"] == 5
    assert normal["valid_rate"] == pytest.approx(4 / 5)
    assert normal["mean_abs_px"] == pytest.approx(np.abs(err).mean())
    assert normal["bias_px"] == pytest.approx(err.mean())
    assert normal["rms_px"] == pytest.approx(np.sqrt((err**2).mean()))
    assert normal["max_px"] == pytest.approx(2.0)
    assert normal["p95_px"] == pytest.approx(np.percentile(np.abs(err), 95))
    # h = (100 - row)/2: a row error e is a height error of -e/2 mm
    assert normal["bias_mm"] == pytest.approx(-err.mean() / 2)
    assert normal["mean_abs_mm"] == pytest.approx(np.abs(err).mean() / 2)
    assert math.isnan(normal["false_detect_rate"])
    assert normal["ms_per_frame"] == 1.5 and normal["scene"] == "s" and normal["extractor"] == "e"

    sat = seg["saturated"]
    assert sat["n"] == 2 and sat["valid_rate"] == 1.0
    assert sat["bias_px"] == pytest.approx(0.5) and sat["max_px"] == pytest.approx(1.0)

    shadow = seg["shadowed"]
    assert shadow["n"] == 2
    assert shadow["false_detect_rate"] == pytest.approx(0.5)  # col 7 reported, col 6 not
    for k in ("mean_abs_px", "bias_px", "rms_px", "p95_px", "max_px", "valid_rate", "mean_abs_mm", "bias_mm"):
        assert math.isnan(shadow[k])


def test_score_perfect_and_empty_extraction():
    t = synthetic_truth()
    perfect = np.array([50.0, 50.5, 51.0, 51.5, 60.0, 60.25, np.nan, np.nan, np.nan, 40.0])
    seg = by_segment(score_line(t, perfect, CAL, scene="s", extractor="e"))
    assert seg["normal"]["max_px"] == 0.0 and seg["normal"]["valid_rate"] == 1.0
    assert seg["normal"]["mean_abs_mm"] == 0.0
    assert seg["shadowed"]["false_detect_rate"] == 0.0
    seg = by_segment(score_line(t, np.full(10, np.nan), CAL, scene="s", extractor="e"))
    assert seg["normal"]["valid_rate"] == 0.0 and math.isnan(seg["normal"]["mean_abs_px"])


def test_crashed_status_gives_three_empty_rows(tmp_path):
    t = synthetic_truth()
    rows = score_line(t, None, CAL, scene="s", extractor="bad", status="crashed", ms_per_frame=math.nan)
    assert [(r["segment"], r["status"], r["n"]) for r in rows] == [
        ("normal", "crashed", 5),
        ("saturated", "crashed", 2),
        ("shadowed", "crashed", 2),
    ]
    assert all(math.isnan(r[k]) for r in rows for k in SCORE_COLUMNS[5:])
    write_scores(tmp_path / "scores.csv", rows)
    with open(tmp_path / "scores.csv", newline="") as f:
        lines = list(csv.reader(f))
    assert lines[1] == ["s", "bad", "crashed", "normal", "5"] + [""] * (len(SCORE_COLUMNS) - 5)


def test_scores_files_and_markdown(tmp_path):
    t = synthetic_truth()
    line = np.array([50.2, 50.3, 51.6, np.nan, 61.0, 60.25, np.nan, 75.0, 10.0, 58.0])
    rows = score_line(t, line, CAL, scene="s", extractor="e", ms_per_frame=2.0)
    path = write_scores(tmp_path / "scores.csv", rows)
    with open(path) as f:
        assert f.readline().strip() == ",".join(SCORE_COLUMNS)
    back = read_scores(path)
    for a, b in zip(back, rows, strict=True):
        for k in SCORE_COLUMNS:
            assert a[k] == b[k] or (isinstance(b[k], float) and math.isnan(a[k]) and math.isnan(b[k]))
    md = scores_markdown(rows)
    lines = md.strip().splitlines()
    assert len(lines) == 5 and lines[0].startswith("| scene | extractor")
    assert "80.0 %" in lines[2] and "50.0 %" in lines[4]


def test_score_rejects_wrong_width():
    with pytest.raises(ValueError, match="line_rows has shape"):
        score_line(synthetic_truth(), np.zeros(9), CAL, scene="s", extractor="e")
