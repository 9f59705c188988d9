"""The perf harness's scan breakdown: phases and shares from ``ScanResult.timings``, the truth's
share against its target, and perf.md's lines for them. (The real scan is timed by the slow
``test_perf.py::test_mitsuba_sections_on_a_tiny_run``.)"""

from __future__ import annotations

import pytest

from bench.harness.perf_pipeline import TRUTH_SHARE_TARGET, scan_breakdown
from bench.reporting.perf_report import scan_breakdown_markdown

#: As ``run_scan`` reports them (bench.pipeline.jobs.scan), numbers chosen by hand.
WINDOWED = {
    "total_s": 20.0,
    "render_s": 12.0,
    "truth_s": 1.0,
    "extract_s": 4.0,
    "cloud_to_mesh_s": 0.5,
    "cache_hits": 0,
    "frames": 200,
    "render_mode": "windowed",
}


def test_breakdown_splits_the_loop_and_shares_the_total():
    b = scan_breakdown(WINDOWED)
    assert b["render_mode"] == "windowed" and b["total_s"] == 20.0
    assert b["other_s"] == pytest.approx(7.0)  # 20 - 12 - 1: load, probe, range image, scores
    assert b["render_s"] + b["truth_s"] + b["other_s"] == pytest.approx(b["total_s"])
    assert b["shares"] == pytest.approx(
        {
            "render_s": 0.6,
            "truth_s": 0.05,
            "other_s": 0.35,
            "extract_s": 0.2,
            "cloud_to_mesh_s": 0.025,
        }
    )
    assert b["truth_share"] == pytest.approx(0.05) and b["truth_share_target"] == TRUTH_SHARE_TARGET == 0.15
    assert b["truth_meets"] is True


def test_truth_over_its_share_misses():
    naive = {**WINDOWED, "truth_s": 4.0, "render_mode": "full_frame"}
    b = scan_breakdown(naive)
    assert b["truth_share"] == pytest.approx(0.2) and b["truth_meets"] is False
    assert b["other_s"] == pytest.approx(4.0)


def test_breakdown_markdown_quotes_the_figures_the_verdict_and_the_command():
    section = {
        "command": "laserbench perf --quick",
        "breakdown": {
            "band": scan_breakdown(WINDOWED),
            "naive": scan_breakdown({**WINDOWED, "truth_s": 4.0, "render_mode": "full_frame"}),
        },
    }
    text = "\n".join(scan_breakdown_markdown(section))
    assert "`laserbench perf --quick`" in text
    assert "| band | windowed | 20.00 | 12.00 s (60.0 %) | 1.00 s (5.0 %) | 7.00 s (35.0 %) |" in text
    assert "| naive | full_frame | 20.00 | 12.00 s (60.0 %) | 4.00 s (20.0 %) |" in text
    assert "cold windowed scan: 5.0 % (target ≤ 15 % on the built-in scenes: **meets**)" in text
    assert scan_breakdown_markdown({"breakdown": {"band": None, "naive": None}}) == []
