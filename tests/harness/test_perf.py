"""Performance harness: perf.json schema on a tiny run, the Pareto front, and compare's rule."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from bench.harness import perf
from bench.reporting import perf_report
from tests.helpers.shared import build_once

TINY = perf.PerfParams(
    repeats=3,
    floor_repeats=5,
    crlb_seeds=6,
    crlb_columns=20,
    spps=(1,),
    reference_spp=4,
    mc_seeds=(2,),
    noise_seeds=2,
    render_repeats=2,
    scan_frames=3,
    growth_repeats=2,
    widths=(320, 640),
    heights=(240, 480),
)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """``(output folder, perf.json's document)`` of one tiny run per test run (any xdist worker);
    the tests only read the folder (and deep-copy the document before changing it)."""

    def build(out):
        doc = perf.run_perf(
            out,
            quick=True,
            scenes=("textbook_profile",),
            extractors=("cog", "gaussian", "max"),
            params=TINY,
            report=perf_report.write_perf_report,
        )
        return out, doc

    return build_once(tmp_path_factory, "perf-tiny-run", build)


def test_perf_json_schema(tiny_run):
    out, doc = tiny_run
    on_disk = json.loads((out / "perf.json").read_text())
    assert on_disk["extractors"] == doc["extractors"]
    for key in ("machine", "commit", "versions", "parameters", "extractors", "render", "scan", "figures"):
        assert key in on_disk, key
    assert on_disk["parameters"]["crlb_seeds"] == TINY.crlb_seeds  # the work done is recorded
    assert on_disk["versions"]["numpy"] == np.__version__
    entries = {(e["name"], e["dtype"]): e for e in on_disk["extractors"]}
    assert set(entries) == {(n, d) for n in ("cog", "gaussian", "max") for d in ("uint8", "uint16")}
    for e in on_disk["extractors"]:
        for key in ("ms_per_frame", "floor_ratio", "rms_normal_px", "rms_saturated_px", "crlb_ratio"):
            assert key in e
        assert e["ms_per_frame"] > 0 and e["floor_ratio"] > 0
        assert e["floor_ratio"] == pytest.approx(e["ms_per_frame"] / e["floor_ms"])
    cog = entries[("cog", "uint8")]
    assert cog["target"] == 1.5 and cog["passed"] == (cog["floor_ratio"] <= 1.5)
    # The targets are the 640 x 480 uint8 frame's (the 12-bit one is for a 2048 x 1088 frame).
    assert entries[("cog", "uint16")]["target"] is None and entries[("cog", "uint16")]["passed"] is None
    # The textbook line is a pixel-integrated Gaussian: cog's noise is within a few x the bound, never below.
    assert 1.0 <= cog["crlb_ratio"] <= 3.0
    assert 0 < cog["rms_normal_px"] < 0.1 and cog["rms_saturated_px"] > 0
    # `max` locks to pixel centres (no variance, all bias): not rated against the bound.
    assert entries[("max", "uint8")]["crlb_ratio"] is None
    assert entries[("cog", "uint16")]["crlb_ratio"] is None
    # No Mitsuba scene: render and scan say so instead of pretending.
    assert "skipped" in on_disk["render"] and "skipped" in on_disk["scan"]


def test_crlb_section_matches_the_textbook_line(tiny_run):
    _, doc = tiny_run
    sec = doc["crlb"]["textbook_profile"]
    # Fitted to the noise-free frame: amplitude 190 counts, sigma 2 px, background 30 counts.
    assert sec["line_amplitude_counts"] == pytest.approx(190.0, rel=1e-4)
    assert sec["line_sigma_px"] == pytest.approx(2.0, rel=1e-4)
    assert sec["background_counts"] == pytest.approx(30.0, rel=1e-4)
    assert sec["crlb_std_px"] >= sec["crlb_known_std_px"] > 0
    assert sec["speckle_row_px"] > 0 and sec["speckle_depth_mm"] == pytest.approx(sec["speckle_row_px"] / 0.8)


def test_report_and_plots_written(tiny_run):
    out, doc = tiny_run
    md = (out / "perf.md").read_text()
    assert "| cog | uint8 |" in md and "significant" in md and "Cramér–Rao" in md
    assert doc["plots"]
    for name in doc["plots"]:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(out.glob(".*.tmp"))  # atomic writes leave no temporaries
    growth = doc["growth"]["width"]["cog"]
    assert [p["size"] for p in growth["points"]] == [320, 640] and growth["slope"] is not None


def test_pareto_front():
    pts = [(1.0, 5.0), (2.0, 3.0), (3.0, 4.0), (0.5, 9.0), (2.0, 3.0), (math.nan, 0.1), (4.0, 1.0)]
    front = perf.pareto_front([p[0] for p in pts], [p[1] for p in pts])
    # (3, 4) is beaten by (2, 3); the duplicate (2, 3) points do not dominate each other; NaN never counts.
    assert front == [3, 0, 1, 4, 6]


def test_perf_fronts_name_the_non_dominated_extractors(tiny_run):
    _, doc = tiny_run
    sec = doc["pareto"]["textbook_profile"]
    pts = {p["extractor"]: p for p in sec["points"]}
    for seg in ("normal", "saturated"):
        front = set(sec[f"front_{seg}"])
        for name, p in pts.items():
            beaten = any(
                q["ms_per_frame"] <= p["ms_per_frame"]
                and q[f"rms_{seg}_px"] <= p[f"rms_{seg}_px"]
                and (q["ms_per_frame"], q[f"rms_{seg}_px"]) != (p["ms_per_frame"], p[f"rms_{seg}_px"])
                for q in pts.values()
            )
            assert (name in front) == (not beaten), (seg, name)


def _fig(value, lo, hi, n=5, kind="time"):
    return {"value": value, "min": lo, "max": hi, "n": n, "unit": "ms", "kind": kind}


def test_compare_significance_rule():
    old = {
        "figures": {
            "noise": _fig(10.0, 9.0, 11.0),
            "faster": _fig(10.0, 9.5, 10.5),
            "slower": _fig(10.0, 9.5, 10.5),
            "once": _fig(10.0, 10.0, 10.0, n=1),
            "error_same": _fig(0.02, 0.02, 0.02, n=1, kind="error"),
            "error_moved": _fig(0.02, 0.02, 0.02, n=1, kind="error"),
            "gone": _fig(1.0, 1.0, 1.0),
        }
    }
    new = {
        "figures": {
            "noise": _fig(10.8, 10.2, 12.0),  # ranges overlap: noise
            "faster": _fig(5.0, 4.8, 5.2),  # well apart: significant
            "slower": _fig(11.0, 10.6, 11.4),  # just apart: significant
            "once": _fig(20.0, 20.0, 20.0, n=1),  # timed once: not judged
            "error_same": _fig(0.02, 0.02, 0.02, n=1, kind="error"),
            "error_moved": _fig(0.021, 0.021, 0.021, n=1, kind="error"),
            "new_only": _fig(1.0, 1.0, 1.0),
        }
    }
    rows = {r["figure"]: r for r in perf.compare(old, new)}
    assert rows["noise"]["significant"] is False
    assert rows["noise"]["ratio_min"] < 1 < rows["noise"]["ratio_max"]
    assert rows["faster"]["significant"] is True and rows["faster"]["ratio"] == pytest.approx(0.5)
    assert rows["slower"]["significant"] is True and rows["slower"]["ratio_min"] > 1
    assert rows["once"]["significant"] is None
    assert rows["error_same"]["significant"] is False
    assert rows["error_moved"]["significant"] is True
    assert rows["gone"]["new"] is None and rows["new_only"]["old"] is None
    text = perf_report.compare_markdown(perf.compare(old, new), only_significant=True)
    assert "faster" in text and "| noise |" not in text and "3 of 8 figures" in text
    assert "Warning" not in text
    old["parameters"], new["parameters"] = {"repeats": 15, "spps": [1]}, {"repeats": 50, "spps": [1]}
    assert perf.parameter_differences(old, new) == ["repeats"]
    warned = perf_report.compare_markdown(
        perf.compare(old, new), differing=perf.parameter_differences(old, new)
    )
    assert warned.startswith("Warning: the runs used different parameters (repeats)")


def test_compare_finds_a_slowdown_planted_in_a_real_run(tiny_run):
    """On the tiny run's own figures: each timing slowed by a factor that puts its new fastest
    sample above its old slowest is reported as significant with that ratio; the deterministic
    figures, unchanged, are not."""
    import copy

    _, doc = tiny_run
    slower, factors = copy.deepcopy(doc), {}
    for key, fig in slower["figures"].items():
        if fig["kind"] == "time" and fig["n"] > 1 and fig["min"]:
            f = 2.0 * fig["max"] / fig["min"]
            fig.update(value=f * fig["value"], min=f * fig["min"], max=f * fig["max"])
            factors[key] = f
    assert factors, "the tiny run has timed figures"
    rows = {r["figure"]: r for r in perf.compare(doc, slower)}
    assert set(rows) == set(doc["figures"])
    for key, row in rows.items():
        if key in factors:
            assert row["significant"] is True and row["ratio"] == pytest.approx(factors[key]), key
        elif doc["figures"][key]["kind"] != "time" and doc["figures"][key]["value"] is not None:
            assert row["significant"] is False, key  # deterministic and unchanged
    # Slowed by less than its own spread, a timing is noise.
    fig = doc["figures"][next(iter(factors))]
    if fig["max"] > fig["min"]:
        nudged = copy.deepcopy(doc)
        bump = 1 + 0.5 * (fig["max"] - fig["min"]) / fig["max"]
        nudged["figures"][next(iter(factors))].update(
            value=bump * fig["value"], min=bump * fig["min"], max=bump * fig["max"]
        )
        row = next(r for r in perf.compare(doc, nudged) if r["figure"] == next(iter(factors)))
        assert row["significant"] is False


def test_cli_compare(tiny_run, tmp_path):
    from bench.cli.main import app

    out, _ = tiny_run
    runner = CliRunner()
    res = runner.invoke(app, ["perf", "compare", str(out), str(out / "perf.json")])
    assert res.exit_code == 0, res.output
    assert "new/old" in res.output and "0 of" in res.output
    res = runner.invoke(app, ["perf", "compare", str(tmp_path / "nope"), str(out)])
    assert res.exit_code == 2
    assert "neither a perf.json" in res.output and "Traceback" not in res.output
    (tmp_path / "perf.json").write_text("{}")
    res = runner.invoke(app, ["perf", "compare", str(tmp_path), str(out)])
    assert res.exit_code == 2 and "no 'figures'" in res.output


def test_bad_arguments_are_one_line_errors(tmp_path):
    with pytest.raises(ValueError, match="sections"):
        perf.run_perf(tmp_path, sections=("nope",))
    with pytest.raises(ValueError, match="frames"):
        perf.run_perf(tmp_path, frames=1)


@pytest.mark.slow
def test_mitsuba_sections_on_a_tiny_run(tmp_path):
    """Render and scan figures of the Mitsuba scene (slow: renders, two fresh processes, three scans)."""
    doc = perf.run_perf(
        tmp_path,
        scenes=("profile_target",),
        extractors=("cog",),
        sections=("render", "scan", "growth"),
        params=TINY,
    )
    r, s = doc["render"], doc["scan"]
    assert r["band_rows"] and len(r["full_s"]) == TINY.render_repeats
    assert [row["spp"] for row in r["convergence"]["rows"]] == list(TINY.spps)
    assert r["cold_process"]["first_render_s"] > 0 and r["fresh_process"]["first_render_s"] > 0
    assert s["frames"] == TINY.scan_frames and s["naive_seconds"] > s["seconds"] > 0
    assert s["cache_hits"] == TINY.scan_frames
    # Same extraction error on both paths (same frames, same seeds, same extractor and threshold).
    assert s["mean_abs_mm"] == pytest.approx(s["naive_mean_abs_mm"], abs=0.02)
    assert doc["growth"]["frames"]["slope"] is not None
    # Where the cold scans' time went: within the timed calls, the loop's phases within the total.
    band, naive = s["breakdown"]["band"], s["breakdown"]["naive"]
    assert band["render_mode"] in ("windowed", "band") and naive["render_mode"] == "full_frame"
    assert 0 < band["total_s"] <= s["seconds"] and 0 < naive["total_s"] <= s["naive_seconds"]
    for b in (band, naive):
        assert b["render_s"] > 0 and b["truth_s"] >= 0 and b["other_s"] >= 0
        assert all(0 <= v <= 1 for v in b["shares"].values() if v is not None), b["shares"]
        assert b["truth_share"] == pytest.approx(b["truth_s"] / b["total_s"])
    assert s["command"] == "laserbench perf"
    assert "The truth's share of the cold" in perf_report.perf_markdown(doc)


@pytest.mark.slow  # two full `laserbench run` processes, cold then warm (acceptance/perf checks it too)
def test_main_job_cold_then_warm(tmp_path):
    """Both runs timed in fresh processes; the warm one takes everything from the caches."""
    m = perf.measure_main_job("textbook_profile")
    assert "error" not in m, m
    assert m["cold_s"] > m["warm_s"] > 0
    assert m["speedup"] == pytest.approx(m["cold_s"] / m["warm_s"])
