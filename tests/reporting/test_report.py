"""Tests of the comparison report (bench.reporting: report, figures) on a tiny textbook results folder."""

from __future__ import annotations

import base64
import functools
import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bench import fileio
from bench.metrics import derived, score
from bench.metrics.rangeimage import RangeImage
from bench.metrics.rows import write_rows
from bench.model.calibration import Calibration
from bench.model.truthtable import TruthTable
from bench.pipeline.experiments.catalog import EXPOSURE_COLUMNS, REPEATABILITY_COLUMNS
from bench.pipeline.experiments.chapter import CHAPTER_COLUMNS
from bench.pipeline.frames.frame import analytic_frame, write_frame
from bench.pipeline.isolation.runner import ExtractorRunner
from bench.pipeline.jobs.suite import comparisons, score_frame, write_scene_scores
from bench.render import scene
from bench.reporting import document, figures, report
from bench.reporting.sections.perf import perf_section
from bench.reporting.sections.provenance import rows_source
from bench.reporting.sections.score_table import score_table
from tests.helpers.paths import ROOT
from tests.helpers.shared import build_once

NAMES = ["cog", "gaussian", "max"]
SCENE = "textbook_profile"


def _results(root: Path) -> Path:
    """A results folder as `laserbench run textbook_profile --extractors cog,gaussian,max` leaves it."""
    frame = analytic_frame(scene.resolve(SCENE))
    folder = write_frame(frame, root / SCENE)
    lines, results = {}, {}
    with ExtractorRunner(NAMES) as runner:
        rows, outcomes = score_frame(frame, NAMES, runner, SCENE, lines=results, lines_out=lines)
    write_scene_scores(folder, rows, frame, outcomes, comparisons(frame, lines))
    write_rows(folder / "rows.csv", results, frame.calibration)
    return root


def _add_optionals(root: Path) -> None:
    """Scan, experiment and perf outputs in the layouts their commands write."""
    rng = np.random.default_rng(3)
    truth = np.tile(np.linspace(0.0, 20.0, 64), (12, 1))
    truth[:, 40:44] = np.nan  # a true hole
    measured = truth + rng.normal(0, 0.05, truth.shape)
    measured[3, 10] = np.nan  # a false hole
    measured[5, 41] = 7.0  # a filled hole
    geometry = dict(resolution_x=0.5, offset_x=-16.0, resolution_y=0.5, offset_y=0.0)
    scan = root / "scan"
    scan.mkdir()
    ri = RangeImage.from_heights(measured, resolution_z=1 / 64, offset_z=-64.0, **geometry)
    ri.write_png(scan / "range.png", scan / "range.json", extra={"scene": "synthetic", "extractor": "cog"})
    RangeImage.heights_to_exr(scan / "truth_range.exr", truth.astype(np.float32))
    fileio.write_json(scan / "scan_scores.json", {"mean_abs_mm": 0.04, "false_holes": 1, "filled_holes": 1})

    exp = root / "experiments" / SCENE
    exp.mkdir(parents=True)
    rep = [
        {"extractor": n, "speckle": sp, "peak": p,
         "std_px": 0.01 * (i + 1) * (250 / p) * (4 if sp == "fresh" else 1), "std_mm": 0.01,
         "n_columns": 10, "n_seeds": 5, "detect_rate": 1.0, "measured_peak": p}
        for i, n in enumerate(NAMES) for sp in ("fresh", "frozen") for p in (220.0, 100.0)
    ]  # fmt: skip
    fileio.write_csv_rows(exp / "repeatability.csv", REPEATABILITY_COLUMNS, rep)
    sweep = [
        {"extractor": n, "exposure_factor": f, "peak_counts": 200 * f, "saturated_fraction": min(f / 4, 1.0),
         "mean_abs_px": 0.05 * f + 0.01 * i, "bias_px": 0.0, "rms_px": 0.07 * f + 0.01 * i, "valid_rate": 1.0}
        for i, n in enumerate(NAMES) for f in (0.3, 1.0, 3.0)
    ]  # fmt: skip
    fileio.write_csv_rows(exp / "exposure.csv", EXPOSURE_COLUMNS, sweep)
    chapter = [
        {"quantity": q, "extractor": n, "value": v, "unit": "px"}
        for q, vals in (("saturated_bias_px", (-0.005, -0.308)), ("repeat_std_px_peak220", (0.101, 0.063)))
        for n, v in zip(("gaussian", "cog_window"), vals, strict=True)
    ]
    (root / "experiments" / "chapter").mkdir()
    fileio.write_csv_rows(root / "experiments" / "chapter" / "chapter.csv", CHAPTER_COLUMNS, chapter)
    broken = root / "experiments" / "broken"
    broken.mkdir()
    (broken / "exposure.csv").write_text("extractor,factor\ncog,1\n")  # not the experiment's columns

    (root / "perf").mkdir()
    perf = [
        {"name": n, "dtype": "uint8", "ms_per_frame": 0.5 * (i + 1), "floor_ratio": 1.2,
         "rms_normal_px": 0.05 / (i + 1), "rms_saturated_px": 0.08, "crlb_ratio": 1.25 / (i + 1)}
        for i, n in enumerate(NAMES)
    ]  # fmt: skip
    fileio.write_json(root / "perf" / "perf.json", {"extractors": perf})


# The three results folders are built once per test run and shared by the xdist workers
# (tests.helpers.shared): every test only reads them, or copies one before changing it.


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    """`laserbench run` output only, no report (copy it before changing anything)."""
    return build_once(tmp_path_factory, "report-base", lambda folder: _results(folder / "results"))


@pytest.fixture(scope="module")
def full(base, tmp_path_factory) -> Path:
    """A results folder with every optional input, report written."""

    def build(folder: Path) -> Path:
        root = folder / "results"
        shutil.copytree(base, root)
        _add_optionals(root)
        report.write_report(root)
        return root

    return build_once(tmp_path_factory, "report-full", build)


@pytest.fixture(scope="module")
def bare(base, tmp_path_factory):
    """Only `laserbench run` output plus a stale figure; report written. Returns (folder, paths).

    Its tests read which pages, notes and figure files there are, never the figures' pixels (the
    full report's tests do): its PNGs are drawn at a third of the report's resolution.
    """

    def build(folder: Path) -> tuple[Path, list[Path]]:
        root = folder / "results"
        shutil.copytree(base, root)
        (root / "figures").mkdir()
        (root / "figures" / "old-plot.png").write_bytes(b"x")
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(figures, "to_png", functools.partial(figures.to_png, dpi=figures.DPI // 3))
            return root, report.write_report(root)

    return build_once(tmp_path_factory, "report-bare", build)


# ------------------------------------------------------------------------------------ outputs

FULL_FIGURES = {
    f"{SCENE}-camera",
    f"{SCENE}-camera-inverted",
    f"{SCENE}-section-normal",
    f"{SCENE}-section-saturated",
    f"{SCENE}-column-error",
    f"{SCENE}-profile",
    f"{SCENE}-segment-rms",
    f"{SCENE}-segment-detection",
    "scan-range",
    "scan-range-error",
    f"{SCENE}-repeatability",
    f"{SCENE}-exposure",
    "perf-pareto",
    "summary-pareto",
}


def test_write_report_returns_both_pages_and_drops_stale_figures(bare):
    root, paths = bare
    assert paths == [root / "report.html", root / "report.md"]
    assert all(p.is_file() and p.stat().st_size > 0 for p in paths)
    assert not (root / "figures" / "old-plot.png").exists()


def test_every_figure_is_written_and_embedded(full):
    names = {p.stem for p in (full / "figures").glob("*.png")}
    assert names == FULL_FIGURES
    text = (full / "report.html").read_text()
    embedded = re.findall(
        r'<figure id="fig-([^"]+)"><img alt="[^"]*" src="data:image/png;base64,([A-Za-z0-9+/=]+)"', text
    )
    assert {k for k, _ in embedded} == FULL_FIGURES
    for key, data in embedded:  # the embedded bytes are the PNG beside report.md
        assert base64.b64decode(data) == (full / "figures" / f"{key}.png").read_bytes()
        assert (full / "figures" / f"{key}.png").stat().st_size < 300_000


def test_html_is_self_contained(full):
    text = (full / "report.html").read_text()
    assert "http:" not in text and "https:" not in text
    assert not re.search(r'src="(?!data:)', text)
    assert "href=" not in text and "<link" not in text and "@import" not in text and "url(" not in text
    assert len(re.findall(r"<img ", text)) == len(FULL_FIGURES)


def test_markdown_links_existing_figures_and_has_tables(full):
    text = (full / "report.md").read_text()
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert len(links) == len(FULL_FIGURES)
    assert all((full / link).is_file() for link in links)
    assert "| extractor | status | segment |" in text and "| --- |" in text


def test_report_opens_with_the_summary(full, bare):
    page = (full / "report.html").read_text()
    heads = re.findall(r"<h2[^>]*>(.*?)</h2>", page, re.S)
    assert heads[0] == "Summary" and heads[1] == f"Scene {SCENE}"
    md = (full / "report.md").read_text()
    summary = md[md.index("## Summary") : md.index(f"## Scene {SCENE}")]
    for part in (
        "Inlier error: normal columns",
        "Time against error",
        "The textbook chapter beside the bench",
    ):
        assert part in summary
    scores = {(r["extractor"], r["segment"]): r for r in score.read_scores(full / SCENE / "scores.csv")}
    cog = scores[("cog", "normal")]
    assert f"| cog | {cog['inlier_rms_px']:.3f} ({cog['gross_errors']:.0f})" in summary.replace("**", "")
    # The chapter's CoG beside the bench's, read from chapter.csv and the scene's scores.
    row = next(line for line in summary.splitlines() if line.startswith("| saturated_bias_px"))
    assert "-0.308" in row and f"{scores[('cog', 'saturated')]['bias_px']:.3f}" in row
    bare_md = (bare[0] / "report.md").read_text()
    assert "experiments/chapter/chapter.csv" in bare_md  # absent: a note, not an error


def test_experiments_say_which_speckle_mode_to_quote(full):
    md = (full / "report.md").read_text()
    experiments = md[md.index("## Experiments") :]
    assert "peak 220 counts, fresh speckle" not in experiments  # in the figure, not the text
    assert "speckle correlation length" in experiments


def test_scene_table_names_the_gross_threshold(full):
    md = (full / "report.md").read_text()
    assert "gross_errors (>1 px)" in md


def test_bare_folder_gets_notes_not_errors(bare):
    bare = bare[0]
    text = (bare / "report.md").read_text()
    assert "No scan output" in text
    assert "No experiment tables" in text
    assert "No perf/perf.json" in text and "no Cramér-Rao line" in text
    names = {p.stem for p in (bare / "figures").glob("*.png")}
    # Without perf.json the Pareto plot comes from scores.csv, per scene.
    assert f"{SCENE}-pareto" in names and "perf-pareto" not in names and "scan-range" not in names


def test_unreadable_optional_inputs_become_notes(full, tmp_path):
    text = (full / "report.md").read_text()
    assert "experiments/broken/exposure.csv unreadable (KeyError" in text
    (tmp_path / "perf").mkdir()
    (tmp_path / "perf" / "perf.json").write_text("{not json")
    doc = document.Document()
    perf_section(doc, tmp_path)
    notes = [p for kind, p in doc.blocks if kind == "note"]
    assert len(notes) == 1 and "perf.json is not valid JSON" in notes[0] and not doc.figures


def test_provenance_names_hash_seed_and_versions(full):
    text = (full / "report.md").read_text()
    meta = json.loads((full / SCENE / "meta.json").read_text())
    assert meta["scene_hash"] in text
    assert "| seed | 0 |" in text
    assert "| numpy |" in text and "| machine |" in text
    assert "per-column rows read from each scene's rows.csv" in text and "recomputed" not in text


def test_folder_without_scenes_is_one_line_error(tmp_path):
    with pytest.raises(report.ReportError, match="holds no scene folder with scores.csv"):
        report.write_report(tmp_path)
    with pytest.raises(report.ReportError, match="is not a folder"):
        report.write_report(tmp_path / "missing")


def test_unreadable_scene_file_names_the_folder(base, tmp_path):
    root = tmp_path / "results"
    shutil.copytree(base, root)
    (root / SCENE / "truth.csv").write_text("col,row\n")
    with pytest.raises(report.ReportError, match=f"{SCENE}.*header must be exactly"):
        report.write_report(root)


# ------------------------------------------------------------------------------ best values


def _row(extractor, segment, status="ok", **metrics):
    base = dict.fromkeys(report.TABLE_COLUMNS, math.nan)
    base.update(extractor=extractor, segment=segment, status=status, n=10)
    base.update(metrics)
    return base


def test_best_cells_per_segment_and_direction():
    rows = [
        _row("a", "normal", mean_abs_px=0.2, bias_px=-0.01, valid_rate=0.90, ms_per_frame=1.0),
        _row("b", "normal", mean_abs_px=0.1, bias_px=0.05, valid_rate=0.95, ms_per_frame=2.0),
        _row("c", "normal", mean_abs_px=0.1, bias_px=math.nan, valid_rate=0.99, ms_per_frame=0.5),
        _row("d", "normal", "crashed", mean_abs_px=0.01, valid_rate=1.0, ms_per_frame=0.1),
        _row("a", "saturated", mean_abs_px=0.5, valid_rate=0.5),
        _row("b", "saturated", mean_abs_px=0.6, valid_rate=0.4),
        _row("a", "shadowed", false_detect_rate=0.3),
        _row("b", "shadowed", false_detect_rate=0.1),
    ]
    best = report.best_cells(rows)
    assert {(i, c) for i, c in best if c == "mean_abs_px"} == {
        (1, "mean_abs_px"),
        (2, "mean_abs_px"),
        (4, "mean_abs_px"),
    }
    assert (0, "bias_px") in best and (1, "bias_px") not in best  # smallest magnitude, not lowest
    assert (2, "valid_rate") in best and (3, "valid_rate") not in best  # crashed rows never compete
    assert (4, "valid_rate") in best and (5, "valid_rate") not in best
    assert (2, "ms_per_frame") in best
    assert (7, "false_detect_rate") in best and (6, "false_detect_rate") not in best
    assert not any(c in ("extractor", "status", "segment", "n") for _, c in best)
    assert not any(c == "rms_px" for _, c in best)  # all NaN: nobody is best


def test_best_cells_are_bold_in_markdown_and_classed_in_html():
    rows = [
        _row("a", "normal", mean_abs_px=0.2, valid_rate=0.9),
        _row("b", "normal", mean_abs_px=0.1, valid_rate=0.8),
    ]
    doc = document.Document()
    doc.table(score_table(rows))
    md = document.render_markdown(doc, "t", "figures")
    line_a = next(line for line in md.splitlines() if line.startswith("| a |"))
    line_b = next(line for line in md.splitlines() if line.startswith("| b |"))
    assert "**0.100**" in line_b and "**0.200**" not in line_a
    assert "**90.0 %**" in line_a and "**80.0 %**" not in line_b
    page = document.render_html(doc, "t")
    assert re.search(r'<td class="num best">0\.100</td>', page)
    assert re.search(r'<td class="num">0\.200</td>', page)


# ---------------------------------------------------------------------------- per-column data


def _gap_truth() -> TruthTable:
    rows = np.array([10.0, 10.5, np.nan, np.nan, 11.0, 11.5])
    heights = np.array([0.0, 1.0, np.nan, np.nan, 2.0, 3.0])
    state = np.array(["valid", "valid", "laser_shadow", "no_target", "valid", "valid"])
    return TruthTable.from_columns(rows, heights, state)


def test_profile_gaps_stay_gaps():
    truth = _gap_truth()
    cal = Calibration.linear(col0=0.0, mm_per_col=1.0, row0=10.0, px_per_mm=-2.0)
    line = np.array([10.0, np.nan, 12.0, np.nan, 11.0, 11.5])  # a miss, a false detection in the shadow
    prof = report.profile_data(truth, cal, {"x": line})
    assert np.array_equal(np.isnan(prof["truth"]), [False, False, True, True, False, False])
    assert np.array_equal(np.isnan(prof["x"]), np.isnan(line))
    np.testing.assert_allclose(prof["x"][[0, 4, 5]], [0.0, 0.5, 0.75])
    # The plotted line keeps the NaN, so matplotlib breaks it instead of bridging the gap.
    fig = figures.line_plot(
        {"x": (prof["col"], prof["x"])},
        xlabel="c",
        ylabel="h",
        reference=("truth", prof["col"], prof["truth"]),
    )
    ydata = {ln.get_label(): np.asarray(ln.get_ydata(), dtype=float) for ln in fig.axes[0].get_lines()}
    assert np.array_equal(np.isnan(ydata["truth"]), np.isnan(prof["truth"]))
    assert np.array_equal(np.isnan(ydata["x"]), np.isnan(line))


def test_column_errors_use_the_nearest_valid_crossing():
    truth = TruthTable(
        cols=np.array([0, 0, 1, 2]),
        rows=np.array([10.0, 20.0, 5.0, np.nan]),
        height_mm=np.array([1.0, 2.0, 3.0, np.nan]),
        state=np.array(["valid", "valid", "valid", "laser_shadow"]),
        saturated=np.zeros(4, dtype=bool),
    )
    err = derived.column_errors(truth, np.array([19.0, np.nan, 4.0]))
    np.testing.assert_allclose(err[0], -1.0)
    assert np.isnan(err[1]) and np.isnan(err[2])  # no report; no valid truth


def test_sections_pick_a_full_gaussian_and_a_clipped_plateau(base):
    s = report.load_scene(base / SCENE)
    picks = report.pick_sections(s.image, s.truth, s.full_scale)
    segments = s.truth.column_segments()
    assert segments[picks["normal"]] == "normal" and segments[picks["saturated"]] == "saturated"
    col = s.image[:, picks["saturated"]]
    assert (col >= s.full_scale).sum() >= 3  # a plateau
    assert s.image[:, picks["normal"]].max() < s.full_scale


def test_the_report_reads_the_rows_run_wrote_and_runs_nothing(base, tmp_path):
    import shutil

    s = report.load_scene(base / SCENE)
    lines = report.read_columns(s)
    assert lines["cog"].status == "ok" and lines["cog"].rows.shape == (s.truth.width,)
    written = {r["extractor"]: r for r in s.scores}
    assert set(lines) == set(written)
    # Without rows.csv (a results folder older than it) the lines are missing, not recomputed.
    copy = tmp_path / SCENE
    shutil.copytree(base / SCENE, copy)
    (copy / "rows.csv").unlink()
    bare = report.read_columns(report.load_scene(copy))
    assert all(line.rows is None and line.status == "no rows" for line in bare.values())
    # The provenance line says where the rows came from, and which scene had none.
    assert "no rows.csv" not in rows_source([s])
    assert f"no rows.csv in {SCENE}" in rows_source([report.load_scene(copy)])


def test_segment_spans_cover_whole_pixels():
    seg = np.array(["normal", "saturated", "saturated", "", "saturated"])
    assert figures.segment_spans(seg, "saturated") == [(0.5, 2.5), (3.5, 4.5)]
    assert figures.segment_spans(seg, "shadowed") == []


def test_pareto_plot_steps_through_the_front_fastest_first():
    points = [("a", 1.0, 0.5), ("b", 2.0, 0.2), ("c", 3.0, 0.3), ("d", 0.5, 0.9), ("e", 2.5, 0.1)]
    fig = figures.pareto({"normal columns": points})
    step = next(ln for ln in fig.axes[0].get_lines() if ln.get_label().startswith("Pareto front"))
    # c is beaten by b (faster and more accurate); the step visits the rest by time.
    assert sorted(set(np.asarray(step.get_xdata(), dtype=float))) == [0.5, 1.0, 2.0, 2.5]


# --------------------------------------------------------------------------------- browser


@pytest.mark.skipif(
    shutil.which("chromium") is None, reason="chromium not installed (apt-get install -y chromium)"
)
def test_report_renders_in_headless_chromium(full, tmp_path):
    shot = tmp_path / "shot.png"
    done = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "check_report_browser.py"), str(full / "report.html"),
         "--screenshot", str(shot), "--min-images", str(len(FULL_FIGURES))],
        capture_output=True, text=True, timeout=240,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    assert f"{len(FULL_FIGURES)}/{len(FULL_FIGURES)} images decoded" in done.stdout
    assert shot.is_file() and shot.stat().st_size > 10_000


@pytest.mark.skipif(
    shutil.which("chromium") is None, reason="chromium not installed (apt-get install -y chromium)"
)
def test_browser_check_fails_on_a_broken_image(tmp_path):
    page = tmp_path / "broken.html"
    page.write_text(
        '<!DOCTYPE html><html><body><h1>x</h1><img alt="bad" src="data:image/png;base64,AAAA"></body></html>'
    )
    done = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "check_report_browser.py"), str(page)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 1
    assert "did not decode" in done.stdout
