"""The report answers "which extractor, how good in mm": mm beside px, ties from the paired
bootstrap, the edge segment, the extractors over whole scans, the predicted sigma's honesty, the
calibration's share of the error, and legible figures (no overlapping labels, no empty legend)."""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.text import Text

from bench import fileio
from bench.reporting import document, figures
from bench.reporting.sections.scan import scan_comparison, scan_section
from bench.reporting.sections.summary import summary_section, tied_with_best


def _row(extractor, segment, mean_abs_px, *, mm=None, n=100, ms=1.0):
    return {
        "scene": "s",
        "extractor": extractor,
        "status": "ok",
        "segment": segment,
        "n": n,
        "mean_abs_px": mean_abs_px,
        "inlier_rms_px": mean_abs_px * 1.2,
        "gross_errors": 0.0,
        "valid_rate": 1.0,
        "mean_abs_mm": mean_abs_px * 1.25 if mm is None else mm,
        "ms_per_frame": ms,
    }


def _comp(a, b, segment, significant):
    return {"a": a, "b": b, "segment": segment, "n": 100, "diff_mean_abs_px": 0.001,
            "ci95": [0.01, 0.02] if significant else [-0.01, 0.01], "significant": significant}  # fmt: skip


def _scene(rows, comparisons=()):
    return SimpleNamespace(
        name="s",
        scores=rows,
        provenance={"comparisons": list(comparisons), "gross_error_px": 1.0},
        extractors=list(dict.fromkeys(r["extractor"] for r in rows)),
    )


def _markdown(build) -> str:
    doc = document.Document()
    build(doc)
    return document.render_markdown(doc, "t", "figures")


# ------------------------------------------------------------------------------------ summary


def test_a_tie_is_marked_where_the_bootstrap_does_not_separate_the_best():
    rows = [_row("a", "normal", 0.050), _row("b", "normal", 0.051), _row("c", "normal", 0.090)]
    comps = [
        _comp("a", "b", "normal", False),
        _comp("a", "c", "normal", True),
        _comp("b", "c", "normal", True),
    ]
    assert tied_with_best(rows, comps, "normal") == {"b"}
    md = _markdown(lambda doc: summary_section(doc, [_scene(rows, comps)], Path("/nonexistent")))
    line = {ln.split("|")[1].strip(): ln for ln in md.splitlines() if ln.startswith("| ")}
    assert "≈" in line["b"] and "≈" not in line["c"] and "≈" not in line["a"]


def test_no_tie_without_a_comparison_or_when_significant():
    rows = [_row("a", "normal", 0.050), _row("b", "normal", 0.051)]
    assert tied_with_best(rows, [_comp("a", "b", "normal", True)], "normal") == set()
    assert tied_with_best(rows, [], "normal") == set()


def test_summary_gives_mm_beside_px_and_the_edge_segment_when_present():
    rows = [_row("a", "normal", 0.05, mm=0.0625), _row("b", "normal", 0.08)]
    without = _markdown(lambda doc: summary_section(doc, [_scene(rows)], Path("/nonexistent")))
    assert "0.060 (0) · 0.062 mm" in without  # inlier rms px (gross) · mean |err| mm
    assert "mm (normal)" in without  # the Pareto ranking's mean |err| mm column
    assert "Inlier error: edge columns" not in without
    rows += [_row("a", "edge", 0.3), _row("b", "edge", 0.4)]
    with_edge = _markdown(lambda doc: summary_section(doc, [_scene(rows)], Path("/nonexistent")))
    assert "Inlier error: edge columns" in with_edge


# ------------------------------------------------------------------------------------ scans


def _binned(scale):
    return [
        {"sigma_mm": s, "rms_error_mm": s * scale, "median_abs_error_mm": s, "within_2sigma": 0.95, "n": 50}
        for s in (0.01, 0.02, 0.04)
    ]


def _scan(folder: Path, extractor: str, mean_abs: float, sigma: float, budget: dict | None = None) -> None:
    folder.mkdir(parents=True)
    scores = {
        "scene": "plate",
        "extractor": extractor,
        "frames": 40,
        "mean_abs_mm": mean_abs,
        "rms_mm": mean_abs * 1.3,
        "coverage": 0.97,
        "cloud_to_mesh_mm": {"mean": mean_abs * 0.9},
        "uncertainty": {"within_2sigma": 0.93, "median_sigma_mm": sigma, "binned": _binned(1.1)},
    }
    if budget:
        scores["calibration_budget"] = budget
    fileio.write_json(folder / "scan_scores.json", scores)


@pytest.fixture
def scans(tmp_path):
    budget = {
        "pixels": 900,
        "fitted": {"mean_abs_mm": 0.06, "p95_abs_mm": 0.15, "bias_mm": 0.01},
        "true": {"mean_abs_mm": 0.04, "p95_abs_mm": 0.11, "bias_mm": 0.0},
        "difference": {"mean_abs_mm": 0.02, "p95_abs_mm": 0.04},
        "map_rms_mm": 0.03,
    }
    _scan(tmp_path / "scan" / "plate" / "cog", "cog", 0.040, 0.02)
    _scan(tmp_path / "scan" / "plate" / "gaussian", "gaussian", 0.045, 0.02)  # within one sigma
    _scan(tmp_path / "scan" / "plate" / "max", "max", 0.200, 0.02, budget)
    return tmp_path


def test_whole_scan_comparison_has_one_row_per_extractor(scans):
    md = _markdown(lambda doc: scan_comparison(doc, scans))
    rows = {ln.split("|")[1].strip(): ln for ln in md.splitlines() if ln.startswith("| ")}
    assert {"cog", "gaussian", "max"} <= set(rows)
    assert "0.0400" in rows["cog"] and "97.0 %" in rows["cog"] and "93.0 %" in rows["cog"]
    assert "0.0360" in rows["cog"]  # cloud-to-mesh mean
    # 0.045 - 0.040 < the predicted 0.02 mm: a tie; 0.2 is not.
    assert "≈" in rows["gaussian"] and "≈" not in rows["max"]
    assert "within 2σ" in md and "median σ mm" in md


def test_scan_section_draws_sigma_against_error_and_states_the_budget(scans):
    doc = document.Document()
    scan_section(doc, scans)
    assert "scan-plate-sigma" in [f.key for f in doc.figures]
    md = document.render_markdown(doc, "t", "figures")
    assert "Calibration error budget" in md
    assert "| difference (calibration's share) | 0.0200 | 0.0400 |" in md


def test_no_scan_is_a_note():
    md = _markdown(lambda doc: scan_comparison(doc, Path("/nonexistent")))
    assert "no whole-scan comparison" in md


# ------------------------------------------------------------------------------------ figures


#: Eleven extractors within a few per cent of each other in time and error, and one far off that
#: sets the axes' scale (as ``max`` does beside the fits).
CROWDED = [
    (f"extractor_{i} (0.0 % gross)", 1.0 + 0.02 * i, 0.100 + 0.002 * ((i * 5) % 11)) for i in range(11)
] + [("slow (2.0 % gross)", 20.0, 0.6)]


def test_pareto_labels_do_not_overlap_on_a_crowded_set():
    pts = CROWDED
    fig = figures.pareto({"normal columns": pts, "saturated columns": [(n, t, 2 * e) for n, t, e in pts]})
    figures.to_png(fig)  # the geometry as saved
    renderer = fig.canvas.get_renderer()
    ax = fig.axes[0]
    boxes = [Text.get_window_extent(t, renderer) for t in ax.texts]
    assert len(boxes) == len(pts)
    clashes = [(i, j) for i, j in itertools.combinations(range(len(boxes)), 2) if boxes[i].overlaps(boxes[j])]
    assert clashes == []
    # Nor does a label cover another point's marker.
    for t, box in zip(ax.texts, boxes, strict=True):
        for _, x, y in pts:
            if (x, y) == tuple(t.xy):
                continue
            px, py = ax.transData.transform((x, y))
            assert not (box.x0 < px < box.x1 and box.y0 < py < box.y1)


def test_overlapping_default_labels_would_have_failed():
    """The check above can fail: labels all at one offset do overlap on the same points."""
    fig = figures._figure((7.5, 4.6))  # the Pareto plot's size
    ax = fig.add_subplot()
    ax.scatter([t for _, t, _ in CROWDED], [e for _, _, e in CROWDED])
    ax.set_xscale("log")
    ax.set_yscale("log")
    for n, t, e in CROWDED:
        ax.annotate(n, (t, e), xytext=(4, 3), textcoords="offset points", fontsize=7)
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    boxes = [Text.get_window_extent(t, r) for t in ax.texts]
    assert any(a.overlaps(b) for a, b in itertools.combinations(boxes, 2))


def test_an_empty_segment_has_no_legend_entry():
    fig = figures.grouped_bars(
        ["a", "b"],
        {"valid rate, normal": [1.0, 0.9], "false detections, shadowed": [math.nan, math.nan]},
        ylabel="share",
    )
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert labels == ["valid rate, normal"]


def test_sigma_figure_draws_each_extractor_and_the_diagonal():
    fig = figures.sigma_calibration({"cog": _binned(1.0), "max": _binned(3.0), "none": []})
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert labels[:2] == ["cog", "max"] and "none" not in labels
    assert any("calibrated" in lb for lb in labels)
    assert np.isfinite(fig.axes[0].get_xlim()).all()
