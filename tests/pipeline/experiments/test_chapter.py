"""``laserbench experiment chapter``: the textbook chapter's quantities with its own methods, and
the analytic 200-line textbook scan."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bench.metrics.rangeimage import RangeImage
from bench.pipeline.experiments import chapter
from tests.helpers.cli import assert_clean_failure, laserbench_inprocess

# The full chapter run (a 200-line analytic scan, ~11 s) backs three tests; they run with the slow
# set (`pytest -m slow`), and acceptance/chapter runs the same command end to end.
slow_chapter = pytest.mark.slow


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    """A chapter run with a short repeatability protocol (the scan is the full 200 lines)."""
    folder = tmp_path_factory.mktemp("chapter")
    rows = chapter.run_chapter(folder, n_seeds=4, n_columns=12)
    return folder, rows


def values(rows):
    return {(r["quantity"], r["extractor"]): r["value"] for r in rows}


@slow_chapter
def test_every_quantity_once_per_method(out):
    folder, rows = out
    with open(folder / "chapter.csv") as f:
        assert f.readline().strip() == "quantity,extractor,value,unit"
    assert {(r["quantity"], r["extractor"]) for r in rows} == {
        (q, e) for q in chapter.QUANTITIES for e in chapter.CHAPTER_EXTRACTORS
    }
    assert len(rows) == len(chapter.QUANTITIES) * len(chapter.CHAPTER_EXTRACTORS)
    md = (folder / "chapter.md").read_text()
    assert all(f"| {q} |" in md for q in chapter.QUANTITIES)


@slow_chapter
def test_the_chapters_findings_on_the_textbook_frame(out):
    v = values(out[1])
    # cog_window: the clipped apex biased one way (up: negative rows), several times the normal error.
    assert v[("saturated_mean_abs_px", "cog_window")] >= 3 * v[("normal_mean_abs_px", "cog_window")]
    assert v[("saturated_bias_px", "cog_window")] <= -0.8 * v[("saturated_mean_abs_px", "cog_window")]
    assert v[("apex_height_error_mm", "cog_window")] > 0.2  # a height overestimate at the apex
    assert v[("saturated_mean_abs_px", "gaussian")] <= 1.5 * v[("normal_mean_abs_px", "gaussian")]
    assert abs(v[("apex_height_error_mm", "gaussian")]) < 0.15
    for e in chapter.CHAPTER_EXTRACTORS:
        assert v[("shadow_columns", e)] == 37 and v[("shadow_flagged", e)] == 37
        # Linear textbook calibration: 1.25 mm per row.
        assert v[("repeat_std_mm_peak220", e)] == pytest.approx(
            1.25 * v[("repeat_std_px_peak220", e)], rel=1e-9
        )


@slow_chapter
def test_the_textbook_scan_range_image(out):
    folder, rows = out
    v = values(rows)
    for e in chapter.CHAPTER_EXTRACTORS:
        assert (v[("range_rows", e)], v[("range_cols", e)]) == (200, 640)
        # The shadow: 37 columns over the prism's 100 lines, never filled in.
        assert v[("range_invalid_px", e)] == 37 * 100
        assert abs(v[("bump_top_mm", e)] - 30.0) <= 0.3
        image = RangeImage.read_png(folder / "scan" / e / "range.png")
        assert not image.valid[50:150, 256:293].any() and image.valid[:50].all()
        assert v[("apex_raw_mm", e)] == pytest.approx(image.heights_mm[chapter.APEX_LINE, 220])
        assert v[("range_peak_mm", e)] == pytest.approx(np.nanmax(image.heights_mm))
        geometry = json.loads((folder / "scan" / e / "range.json").read_text())
        assert geometry["resolution_z"] == chapter.RESOLUTION_Z_MM
    # The fit reads the prism and its apex within 0.15 mm; cog_window's apex bias shows as a higher top.
    assert abs(v[("prism_top_mm", "gaussian")] - 50.0) <= 0.15
    assert abs(v[("apex_raw_mm", "gaussian")] - 50.0) <= 0.3
    assert v[("prism_top_mm", "cog_window")] > v[("prism_top_mm", "gaussian")] + 0.2


def test_scan_truth_has_a_round_bump_and_a_shadow_band():
    tb = chapter._textbook_module()
    prism, bump, plateau, shadow = chapter._scan_geometry(tb)
    assert prism.shape == (200, 640) and prism[:50].max() == 0 and prism[99, 220] == pytest.approx(50.0)
    assert bump.max() == pytest.approx(30.0, abs=0.05)
    # Round: the cap's footprint is as long along the scan as across it (1.25 mm per line and column).
    on = bump > 0
    assert abs(on.any(axis=1).sum() - on.any(axis=0).sum()) <= 2
    assert shadow.sum() == 37 * 100 and plateau.sum() == 49 * 100


def test_ridge_top_reads_a_sharp_ridge_that_a_5x5_window_straddles():
    from bench.metrics.range_scores import top_height

    cols = np.arange(41)
    ridge = np.tile(50.0 - 0.625 * np.abs(cols - 20), (30, 1))
    region = np.ones_like(ridge, dtype=bool)
    assert chapter.ridge_top(ridge, region) == pytest.approx(50.0)
    assert top_height(ridge, region) == pytest.approx(49.375)


def test_cli_chapter_refuses_a_scene_and_others_need_one(tmp_path):
    rc, out, err = laserbench_inprocess("experiment", "chapter", "textbook_profile", "--out", tmp_path / "c")
    assert_clean_failure(rc, out, err, "chapter takes no scene")
    assert rc == 2
    rc, out, err = laserbench_inprocess("experiment", "repeatability", "--out", tmp_path / "r")
    assert_clean_failure(rc, out, err, "needs a scene")
    rc, out, err = laserbench_inprocess("experiment", "nope", "--out", tmp_path / "r")
    assert_clean_failure(rc, out, err, "known: segments, repeatability, exposure, chapter")


def test_run_writes_comparisons_and_the_gross_threshold(tmp_path):
    rc, out, err = laserbench_inprocess(
        "run", "textbook_profile", "--out", tmp_path, "--extractors", "cog,cog_window", "--gross-px", "0.5",
        "--no-report",
    )  # fmt: skip
    assert rc == 0, err
    doc = json.loads((tmp_path / "textbook_profile" / "scores.json").read_text())
    assert doc["gross_error_px"] == 0.5
    pairs = {(c["a"], c["b"], c["segment"]) for c in doc["comparisons"]}
    assert pairs == {("cog", "cog_window", "normal"), ("cog", "cog_window", "saturated")}
    sat = next(c for c in doc["comparisons"] if c["segment"] == "saturated")
    assert sat["significant"] and sat["ci95"][1] < 0  # cog's plateau centring beats the fixed window
    assert "gross_errors (>0.5 px)" in (tmp_path / "textbook_profile" / "scores.md").read_text()
    assert "gross (>0.5 px)" in out
    rc, out, err = laserbench_inprocess("run", "textbook_profile", "--out", tmp_path / "x", "--gross-px", "0")
    assert_clean_failure(rc, out, err, "--gross-px")
