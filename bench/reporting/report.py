"""Extractor comparison report: one self-contained HTML page and a Markdown page with PNG figures.

:func:`write_report` reads a results folder written by ``laserbench run`` (``<scene>/frame.png``,
``truth.csv``, ``calibration.json``, ``meta.json``, ``scores.csv``, ``scores.json``) plus what
other commands may have left beside it, and writes

``report.html``   every figure embedded as a base64 ``data:image/png`` URI, no external reference
``report.md``     the same content, figures linked as ``figures/<name>.png``
``figures/``      the PNGs (rewritten each time; stale ones removed)

Optional inputs (a note in the report when absent, never an error):
``scan/`` (or ``scan/<name>/``) from ``laserbench scan``: ``range.png`` + ``range.json``,
``truth_range.exr``, ``scan_scores.json``; ``experiments/<scene>/repeatability.csv`` and
``exposure.csv`` from ``laserbench experiment``; ``perf/perf.json`` from ``laserbench perf``.

``scores.csv`` holds only aggregates, so per-column rows are recomputed: every extractor named in
a scene's scores runs again on that scene's ``frame.png`` through the isolated runner
(third-party plugins stay crash-isolated). The built-ins are deterministic, so these are the
rows that were scored.
"""

from __future__ import annotations

import base64
import csv
import dataclasses
import html
import json
import math
import re
import sys
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bench import fileio, markdown
from bench.metrics import score
from bench.metrics.derived import column_errors, true_top_heights
from bench.model.calibration import Calibration
from bench.model.truthtable import TruthTable
from bench.reporting import figures

__all__ = [
    "TABLE_COLUMNS",
    "ColumnLine",
    "ReportError",
    "SceneResults",
    "best_cells",
    "column_errors",
    "read_columns",
    "find_scenes",
    "load_scene",
    "pick_sections",
    "profile_data",
    "true_top_heights",
    "write_report",
]

#: Columns of the summary table (``scene`` is the section heading instead).
TABLE_COLUMNS = score.SCORE_COLUMNS[1:]
#: Best = lowest value.
_LOWER_IS_BETTER = frozenset(
    {"mean_abs_px", "rms_px", "p95_px", "max_px", "mean_abs_mm", "ms_per_frame", "false_detect_rate"}
    | {"median_abs_px", "gross_errors", "inlier_rms_px"}
)
#: Best = lowest magnitude (a bias is good when near zero, whatever its sign).
_NEAR_ZERO_IS_BETTER = frozenset({"bias_px", "bias_mm", "inlier_bias_px"})
_HIGHER_IS_BETTER = frozenset({"valid_rate"})
#: Folders of a results directory that are not scenes.
_NOT_SCENES = frozenset({"figures", "scan", "experiments", "perf"})
#: Rows shown either side of the true row in the cross-sections, px.
SECTION_HALF_WINDOW = 15
#: Rows either side of the true row searched for a column's peak, px.
PEAK_RADIUS_PX = 3
#: A "full Gaussian" column peaks below this share of full scale.
UNCLIPPED_SHARE = 0.9


class ReportError(ValueError):
    """A results folder the report cannot be built from (one line)."""


# -------------------------------------------------------------------------------------- inputs


@dataclasses.dataclass
class SceneResults:
    """One scene's files from a results folder.

    Attributes
    ----------
    name : str
        Scene name (the folder name).
    folder : Path
    image : (H, W) uint8 or uint16
        ``frame.png``, counts.
    truth : TruthTable
    calibration : Calibration
    meta : dict
        ``meta.json``.
    scores : list of dict
        ``scores.csv`` rows (:data:`bench.metrics.score.SCORE_COLUMNS`).
    provenance : dict
        ``scores.json`` without its rows ({} if absent).
    """

    name: str
    folder: Path
    image: np.ndarray
    truth: TruthTable
    calibration: Calibration
    meta: dict
    scores: list[dict]
    provenance: dict

    @property
    def full_scale(self) -> float:
        """ADC full scale, counts (from meta; else from the PNG's bit depth)."""
        fs = self.meta.get("full_scale")
        if isinstance(fs, int | float) and fs > 0:
            return float(fs)
        bits = self.meta.get("bits")
        return float(2 ** int(bits) - 1) if bits else float(np.iinfo(self.image.dtype).max)

    @property
    def extractors(self) -> list[str]:
        """Extractor names in the order of ``scores.csv``."""
        return list(dict.fromkeys(r["extractor"] for r in self.scores))


def find_scenes(results_dir: Path) -> list[Path]:
    """Scene folders of a results folder (those holding ``scores.csv``), sorted by name."""
    return sorted(
        p
        for p in Path(results_dir).iterdir()
        if p.is_dir() and p.name not in _NOT_SCENES and (p / "scores.csv").is_file()
    )


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ReportError(f"{path} is not valid JSON ({exc.msg})") from None


def load_scene(folder: Path) -> SceneResults:
    """Read one scene folder (ReportError naming the file when one is missing or unreadable)."""
    folder = Path(folder)
    needed = ("frame.png", "truth.csv", "calibration.json", "scores.csv")
    missing = [n for n in needed if not (folder / n).is_file()]
    if missing:
        raise ReportError(f"scene folder {folder} lacks {', '.join(missing)}")
    try:
        image = fileio.read_png(folder / "frame.png")
        truth = TruthTable.read(folder / "truth.csv")
        calibration = Calibration.from_json(_read_json(folder / "calibration.json"))
        rows = score.read_scores(folder / "scores.csv")
    except (ValueError, KeyError, OSError) as exc:
        raise ReportError(f"{folder}: {exc}") from None
    if image.ndim != 2 or image.shape[1] != truth.width:
        raise ReportError(
            f"{folder}: frame.png is {image.shape[1]} columns wide, truth.csv has {truth.width}"
        )
    meta = _read_json(folder / "meta.json") if (folder / "meta.json").is_file() else {}
    provenance = _read_json(folder / "scores.json") if (folder / "scores.json").is_file() else {}
    if isinstance(provenance, dict):
        provenance = {k: v for k, v in provenance.items() if k != "rows"}
    else:
        provenance = {}
    return SceneResults(folder.name, folder, image, truth, calibration, meta, rows, provenance)


# ---------------------------------------------------------------------------------- per column


@dataclasses.dataclass(frozen=True)
class ColumnLine:
    """One extractor's line on one frame.

    Attributes
    ----------
    name : str
    status : str
        Runner status (``ok``, ``crashed``, ...), or ``no rows`` when rows.csv lacks the line.
    message : str
        One line when not ok.
    rows : (W,) float64 or None
        Extracted rows, NaN where no line; None unless ``status == "ok"``.
    """

    name: str
    status: str
    message: str
    rows: np.ndarray | None


def read_columns(scene: SceneResults) -> dict[str, ColumnLine]:
    """Every extractor's line on the scene's frame, as ``run`` wrote it (``rows.csv``), with its
    status from ``scores.csv`` and reason from ``scores.json``. The report never runs an extractor:
    an extractor without rows (not ok, or a results folder older than ``rows.csv``) has none.
    """
    from bench.metrics.rows import read_rows

    path = scene.folder / "rows.csv"
    try:
        found = read_rows(path, scene.truth.width) if path.is_file() else {}
    except (OSError, ValueError) as exc:
        raise ReportError(str(exc)) from None
    outcomes = scene.provenance.get("outcomes", {}) if isinstance(scene.provenance, dict) else {}
    out = {}
    for name in scene.extractors:
        status = next(r["status"] for r in scene.scores if r["extractor"] == name)
        message = str((outcomes.get(name) or {}).get("message", "")) if isinstance(outcomes, dict) else ""
        rows = found.get(name) if status == "ok" else None
        if status == "ok" and rows is None:
            status, message = "no rows", "rows.csv lacks this extractor (re-run `laserbench run`)"
        out[name] = ColumnLine(name, status, message, rows)
    return out


def profile_data(
    truth: TruthTable, calibration: Calibration, lines: Mapping[str, np.ndarray]
) -> dict[str, np.ndarray]:
    """The single-frame profile: true and measured heights per column, gaps as NaN.

    Parameters
    ----------
    truth : TruthTable
    calibration : Calibration
        Image -> laser plane; measured height = ``calibration.height_mm(col, row)``.
    lines : dict of name -> (W,) float64 rows
        NaN where an extractor reports no line.

    Returns
    -------
    dict
        ``col`` (W,) float64 column index; ``truth`` (W,) mm; one (W,) mm array per line. Every
        NaN of the inputs stays NaN: nothing is interpolated across a gap.
    """
    cols = np.arange(truth.width, dtype=np.float64)
    out = {"col": cols, "truth": true_top_heights(truth)}
    for name, rows in lines.items():
        r = np.asarray(rows, dtype=np.float64)
        out[name] = np.where(
            np.isfinite(r), np.asarray(calibration.height_mm(cols, r), dtype=np.float64), np.nan
        )
    return out


def pick_sections(image: np.ndarray, truth: TruthTable, full_scale: float) -> dict[str, int | None]:
    """Columns for the two cross-sections.

    ``normal``: among normal columns with one valid crossing, the one with the highest peak still
    below ``UNCLIPPED_SHARE`` of full scale (a tall, complete Gaussian). ``saturated``: among
    saturated columns with one valid crossing, the one with the most clipped pixels near the
    true row (the widest plateau). None when the scene has no such column.

    Returns
    -------
    dict with keys ``normal`` and ``saturated`` -> column index or None
    """
    img = np.asarray(image, dtype=np.float64)
    h = img.shape[0]
    true_rows, _ = truth.valid_crossings()
    single = np.isfinite(true_rows).sum(axis=1) == 1
    centre = np.rint(np.nan_to_num(true_rows[:, 0], nan=-1e9))
    segments = truth.column_segments()
    cols = np.arange(truth.width)

    def window(radius: int) -> tuple[np.ndarray, np.ndarray]:
        rows = centre[:, None] + np.arange(-radius, radius + 1)
        inside = (rows >= 0) & (rows < h)
        values = np.where(inside, img[np.where(inside, rows, 0).astype(np.intp), cols[:, None]], -np.inf)
        return values, inside

    peaks = window(PEAK_RADIUS_PX)[0].max(axis=1)
    values, inside = window(SECTION_HALF_WINDOW)
    clipped = ((values >= full_scale) & inside).sum(axis=1)
    out: dict[str, int | None] = {"normal": None, "saturated": None}
    normal = single & (segments == "normal")
    if normal.any():
        tall = normal & (peaks < UNCLIPPED_SHARE * full_scale)
        pool = tall if tall.any() else normal
        out["normal"] = int(np.argmax(np.where(pool, peaks, -np.inf)))
    saturated = single & (segments == "saturated")
    if saturated.any():
        # Most clipped pixels first, then the higher peak.
        rank = np.where(saturated, clipped * (full_scale + 1.0) + peaks, -np.inf)
        out["saturated"] = int(np.argmax(rank))
    return out


# ------------------------------------------------------------------------------- summary table


def _best_key(column: str, value: float) -> float:
    if column in _NEAR_ZERO_IS_BETTER:
        return abs(value)
    if column in _HIGHER_IS_BETTER:
        return -value
    return value


def best_cells(
    rows: Sequence[Mapping[str, Any]], columns: Sequence[str] = TABLE_COLUMNS
) -> set[tuple[int, str]]:
    """Cells holding the best value of their column within their segment.

    Best is the lowest value for errors, times and ``false_detect_rate``, the smallest magnitude
    for biases and the highest ``valid_rate``. Only rows with status ``ok`` and a finite value
    compete; ties are all best. Columns that are not metrics (text, ``n``) never are.

    Parameters
    ----------
    rows : sequence of dict
        Score rows (keys of :data:`bench.metrics.score.SCORE_COLUMNS`).
    columns : sequence of str
        Columns to judge.

    Returns
    -------
    set of (row index, column)
    """
    judged = [c for c in columns if c in _LOWER_IS_BETTER | _NEAR_ZERO_IS_BETTER | _HIGHER_IS_BETTER]
    best: set[tuple[int, str]] = set()
    segments = dict.fromkeys(r.get("segment", "") for r in rows)
    for segment in segments:
        members = [
            i for i, r in enumerate(rows) if r.get("segment", "") == segment and r.get("status") == "ok"
        ]
        for column in judged:
            scored = []
            for i in members:
                v = rows[i].get(column)
                if isinstance(v, int | float) and math.isfinite(v):
                    scored.append((_best_key(column, float(v)), i))
            if not scored:
                continue
            top = min(k for k, _ in scored)
            tol = 1e-12 * max(abs(top), 1.0)
            best.update((i, column) for k, i in scored if k - top <= tol)
    return best


# ------------------------------------------------------------------------------ document model


@dataclasses.dataclass
class _Figure:
    key: str
    title: str
    png: bytes
    caption: str = ""


@dataclasses.dataclass
class _Table:
    header: list[str]
    cells: list[list[str]]
    best: set[tuple[int, int]] = dataclasses.field(default_factory=set)
    numeric: set[int] = dataclasses.field(default_factory=set)


class _Document:
    """Blocks shared by the HTML and Markdown renderers: (kind, payload)."""

    def __init__(self):
        self.blocks: list[tuple[str, Any]] = []
        self.figures: list[_Figure] = []

    def heading(self, level: int, text: str) -> None:
        self.blocks.append((f"h{level}", text))

    def text(self, text: str) -> None:
        self.blocks.append(("p", text))

    def note(self, text: str) -> None:
        self.blocks.append(("note", text))

    def table(self, table: _Table) -> None:
        self.blocks.append(("table", table))

    def figure_row(self, items: Sequence[_Figure]) -> None:
        items = list(items)
        if items:
            self.figures += items
            self.blocks.append(("figures", items))


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "x"


def _figure(key: str, title: str, fig, caption: str = "") -> _Figure:
    return _Figure(_slug(key), title, figures.to_png(fig), caption)


# -------------------------------------------------------------------------------- the sections


def _score_table(rows: Sequence[Mapping[str, Any]], provenance: Mapping[str, Any] | None = None) -> _Table:
    """Score rows as a table; with ``scores.json``'s provenance the ``gross_errors`` header names
    its threshold and a best mean |error| within the bootstrap noise of the runner-up gets ``≈``."""
    from bench.metrics.robust_stats import GROSS_ERROR_PX, best_not_significant

    provenance = provenance or {}
    order = {s: i for i, s in enumerate(("normal", "saturated", "shadowed"))}
    ordered = sorted(rows, key=lambda r: (order.get(r["segment"], 9), r["extractor"]))
    best = best_cells(ordered)
    cols = list(TABLE_COLUMNS)
    comps = provenance.get("comparisons")
    ties = best_not_significant(ordered, comps) if isinstance(comps, list) else {}
    cells = []
    for r in ordered:
        row = [score._fmt(c, r[c]) for c in cols]
        tie = ties.get(r["segment"])
        if tie and tie["best"] == r["extractor"]:
            row[cols.index("mean_abs_px")] += " ≈"
        cells.append(row)
    gross_px = provenance.get("gross_error_px", GROSS_ERROR_PX)
    return _Table(
        header=[score.column_header(c, gross_px) for c in cols],
        cells=cells,
        best={(i, cols.index(c)) for i, c in best},
        numeric={j for j, c in enumerate(cols) if c not in ("extractor", "status", "segment")},
    )


def _segment_table(scene: SceneResults) -> _Table:
    masks = scene.truth.segment_masks()
    spans = {name: figures.segment_spans(scene.truth.column_segments(), name) for name in masks}
    cells = [
        [
            name,
            str(int(masks[name].sum())),
            ", ".join(f"{a + 0.5:.0f}-{b - 0.5:.0f}" for a, b in spans[name]) or "none",
        ]
        for name in masks
    ]
    return _Table(["segment", "columns", "column runs"], cells, numeric={1})


def _status_reasons(doc: _Document, scene: SceneResults) -> None:
    """Why each extractor that is not ``ok`` is not (from ``scores.json``'s outcomes)."""
    outcomes = scene.provenance.get("outcomes") or {}
    bad = [(n, o) for n, o in outcomes.items() if isinstance(o, dict) and o.get("status") != "ok"]
    if bad:
        doc.text("Extractors that did not finish, with the reason (signal, exception, limit hit):")
        doc.table(
            _Table(
                ["extractor", "status", "reason"],
                [[n, str(o.get("status")), str(o.get("message") or "")] for n, o in bad],
            )
        )


def _scene_section(
    doc: _Document, scene: SceneResults, lines: Mapping[str, ColumnLine], pareto_here: bool
) -> None:
    name = scene.name
    truth = scene.truth
    segments = truth.column_segments()
    spans = {s: figures.segment_spans(segments, s) for s in ("saturated", "shadowed")}
    fs = scene.full_scale
    doc.heading(2, f"Scene {name}")
    doc.heading(3, "Scores per segment")
    doc.text(
        "Per-segment scores from `scores.csv` (errors: extracted row minus the nearest valid true crossing). "
        "The best value of each column within a segment is highlighted: lowest for errors, time and "
        "false detections, smallest magnitude for biases, highest valid rate. `≈` marks a best mean "
        "|error| that a paired bootstrap over the columns does not tell apart from the runner-up's "
        "(95 % interval of the difference holds 0; scores.json `comparisons`)."
    )
    doc.table(_score_table(scene.scores, scene.provenance))
    doc.table(_segment_table(scene))
    _status_reasons(doc, scene)

    doc.heading(3, "Camera view")
    doc.figure_row(
        _figure(
            f"{name}-camera{'-inverted' if inv else ''}",
            f"{name}: frame{' (inverted)' if inv else ''}",
            figures.camera_view(scene.image, spans, full_scale=fs, inverted=inv, title=f"{name}: frame.png"),
            "Saturated columns tinted orange, shadowed (laser shadow or camera occlusion) grey.",
        )
        for inv in (False, True)
    )

    doc.heading(3, "Cross-sections")
    picks = pick_sections(scene.image, truth, fs)
    true_rows, _ = truth.valid_crossings()
    items = []
    for kind, col in picks.items():
        if col is None:
            doc.note(
                f"No {kind} column with a single valid crossing in {name}: that cross-section is left out."
            )
            continue
        tr = true_rows[col][np.isfinite(true_rows[col])]
        centre = int(round(float(tr[0])))
        items.append(
            _figure(
                f"{name}-section-{kind}",
                f"{name}: {kind} column {col}",
                figures.cross_section(
                    scene.image[:, col],
                    true_rows=tr.tolist(),
                    full_scale=fs,
                    window=(centre - SECTION_HALF_WINDOW, centre + SECTION_HALF_WINDOW + 1),
                    title=f"{name}: {kind} column {col} (true row {tr[0]:.2f})",
                ),
            )
        )
    doc.figure_row(items)

    ok = {n: ln.rows for n, ln in lines.items() if ln.status == "ok"}
    failed = [f"{n} ({ln.status}: {ln.message})" for n, ln in lines.items() if ln.status != "ok"]
    if failed:
        doc.note("Left out of the per-column figures (no line on the re-run): " + "; ".join(failed) + ".")
    cols = np.arange(truth.width, dtype=np.float64)
    doc.heading(3, "Per-column error")
    if ok:
        errors = {n: column_errors(truth, r) for n, r in ok.items()}
        finite = np.concatenate([np.abs(e[np.isfinite(e)]) for e in errors.values()] + [np.zeros(1)])
        lim = max(float(np.percentile(finite, 99.5)) * 1.15, 0.1)
        doc.figure_row(
            [
                _figure(
                    f"{name}-column-error",
                    f"{name}: per-column error",
                    figures.line_plot(
                        {n: (cols, e) for n, e in errors.items()},
                        xlabel="column (px)",
                        ylabel="extracted - true row (px)",
                        title=f"{name}: error per column (gaps: no line or no valid truth)",
                        spans=spans,
                        ylim=(-lim, lim),
                        facet_cols=3,
                    ),
                )
            ]
        )
        doc.heading(3, "Reconstructed profile")
        prof = profile_data(truth, scene.calibration, ok)
        doc.figure_row(
            [
                _figure(
                    f"{name}-profile",
                    f"{name}: single-frame profile",
                    figures.line_plot(
                        {n: (cols, prof[n]) for n in ok},
                        xlabel="column (px)",
                        ylabel="height (mm)",
                        title=f"{name}: heights via calibration.json against the truth (gaps left blank)",
                        reference=("truth", cols, prof["truth"]),
                        spans=spans,
                    ),
                    "Missing data stays missing: shadowed or undetected columns break the line.",
                )
            ]
        )
    else:
        doc.note(f"No extractor produced a line on {name}'s frame.png: per-column figures left out.")

    names = scene.extractors
    by = {(r["extractor"], r["segment"]): r for r in scene.scores}
    doc.heading(3, "Error and detection by segment")

    def metric(n: str, segment: str, key: str) -> float:
        return by.get((n, segment), {}).get(key, math.nan)

    doc.figure_row(
        [
            _figure(
                f"{name}-segment-rms",
                f"{name}: rms error by segment",
                figures.grouped_bars(
                    names,
                    {s: [metric(n, s, "rms_px") for n in names] for s in ("normal", "saturated")},
                    ylabel="rms error (px)",
                    title=f"{name}: rms error by segment (scores.csv)",
                ),
            ),
            _figure(
                f"{name}-segment-detection",
                f"{name}: detection by segment",
                figures.grouped_bars(
                    names,
                    {
                        "valid rate, normal": [metric(n, "normal", "valid_rate") for n in names],
                        "valid rate, saturated": [metric(n, "saturated", "valid_rate") for n in names],
                        "false detections, shadowed": [
                            metric(n, "shadowed", "false_detect_rate") for n in names
                        ],
                    },
                    ylabel="share of the segment's columns",
                    title=f"{name}: columns reported, by segment (scores.csv)",
                ),
                "Valid rate: truth-valid columns with a line; false detections: shadowed columns with one.",
            ),
        ]
    )
    if pareto_here:
        doc.heading(3, "Time against error")
        doc.note(
            "No perf/perf.json (from `laserbench perf`): Pareto plot from the main job's timings "
            "(`ms_per_frame`) and inlier rms errors (gross errors left out, their rate in the labels); "
            "no Cramér-Rao line."
        )
        doc.figure_row([_figure(f"{name}-pareto", f"{name}: time against error", _scores_pareto(scene))])


def _scores_pareto(scene: SceneResults):
    from bench.metrics.robust_stats import pareto_ranking

    series = {}
    for segment in ("normal", "saturated"):
        series[f"{segment} columns"] = [
            (f"{p['extractor']} ({100 * p['gross_rate']:.1f} % gross)", p["ms_per_frame"], p["inlier_rms_px"])
            for p in pareto_ranking(scene.scores, segment)
        ]
    return figures.pareto(
        series,
        ylabel="inlier rms error (px)",
        title=f"{scene.name}: time against inlier rms error (scores.csv)",
    )


def _scan_dirs(results_dir: Path) -> list[Path]:
    root = results_dir / "scan"
    if not root.is_dir():
        return []
    if (root / "range.png").is_file():
        return [root]
    return sorted(p for p in root.iterdir() if p.is_dir() and (p / "range.png").is_file())


def _scan_section(doc: _Document, results_dir: Path) -> None:
    from bench.metrics.rangeimage import RangeImage, read_heights_exr

    doc.heading(2, "Scan: range image")
    doc.text(
        "Holes, pixel by pixel against the truth range image: a *true hole* is a pixel where the truth "
        "has no surface point (laser shadow, camera occlusion, no target); a *false hole* is a pixel "
        "where the truth has a surface point but the extractor reported no height; a *filled hole* is a "
        "pixel where the truth has none but the extractor reported a height anyway."
    )
    dirs = _scan_dirs(results_dir)
    if not dirs:
        doc.note(
            "No scan output in this results folder (expected scan/range.png + range.json + truth_range.exr "
            "from `laserbench scan SCENE --out RESULTS/scan`): range image and error map left out."
        )
        return
    for folder in dirs:
        label = folder.relative_to(results_dir).as_posix()
        try:
            ri = RangeImage.read_png(folder / "range.png", folder / "range.json")
        except (ValueError, OSError) as exc:
            doc.note(f"{label}: range image unreadable ({exc}); left out.")
            continue
        heights = ri.heights_mm
        x, y = ri.x_mm, ri.y_mm
        rx, ry = ri.resolution_x, ri.resolution_y
        extent = (x[0] - rx / 2, x[-1] + rx / 2, y[-1] + ry / 2, y[0] - ry / 2)
        what = f"{ri.meta.get('scene', label)}, {ri.meta.get('extractor', '?')}, {ri.shape[0]} frames"
        items = [
            _figure(
                f"{label}-range",
                f"{label}: range image",
                figures.image_map(
                    heights, cmap="gray", label="height (mm)", title=f"Range image ({what})", extent=extent
                ),
            )
        ]
        truth_path = folder / "truth_range.exr"
        if truth_path.is_file():
            truth = read_heights_exr(truth_path).astype(np.float64)
            if truth.shape == heights.shape:
                m_ok, t_ok = np.isfinite(heights), np.isfinite(truth)
                items.append(
                    _figure(
                        f"{label}-range-error",
                        f"{label}: error map",
                        figures.image_map(
                            heights - truth,
                            cmap="RdBu_r",
                            label="measured - true height (mm)",
                            title=f"Error against truth_range.exr ({what})",
                            extent=extent,
                            symmetric=True,
                            overlays={
                                "false hole": (t_ok & ~m_ok, "#e377c2"),
                                "filled hole": (~t_ok & m_ok, "#ffd700"),
                            },
                        ),
                        "Black: invalid in both; magenta: truth valid, no measurement; yellow: measured "
                        "where the truth has no surface.",
                    )
                )
            else:
                doc.note(
                    f"{label}: truth_range.exr is {truth.shape}, range.png {heights.shape}: no error map."
                )
        else:
            doc.note(f"{label}: no truth_range.exr beside range.png: error map left out.")
        doc.figure_row(items)
        scores_path = folder / "scan_scores.json"
        try:
            s = _read_json(scores_path) if scores_path.is_file() else None
        except ReportError as exc:
            doc.note(f"{exc}: scan scores left out.")
            s = None
        if isinstance(s, dict):
            keys = (
                "mean_abs_mm",
                "bias_mm",
                "rms_mm",
                "coverage",
                "false_holes",
                "filled_holes",
                "true_holes",
            )
            doc.table(
                _Table(["metric", "value"], [[k, _plain(s.get(k))] for k in keys if k in s], numeric={1})
            )


def _read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _num(text: str | None) -> float:
    try:
        return float(text) if text not in (None, "") else math.nan
    except ValueError:
        return math.nan


def _repeatability_figure(name: str, rows: list[dict[str, str]]) -> _Figure:
    names = list(dict.fromkeys(r["extractor"] for r in rows))
    # (speckle, peak) groups; tables written before the speckle column are one mode ("").
    groups = list(dict.fromkeys((r.get("speckle", ""), r["peak"]) for r in rows))
    by = {(r["extractor"], r.get("speckle", ""), r["peak"]): _num(r["std_px"]) for r in rows}
    return _figure(
        f"{name}-repeatability",
        f"{name}: repeatability",
        figures.grouped_bars(
            names,
            {
                f"peak {_num(p):g} counts" + (f", {sp} speckle" if sp else ""): [
                    by.get((n, sp, p), math.nan) for n in names
                ]
                for sp, p in groups
            },
            ylabel="row std over seeds (px)",
            title=f"{name}: repeatability on flat belt columns",
        ),
    )


def _exposure_figure(name: str, rows: list[dict[str, str]]) -> _Figure:
    series: dict[str, tuple[list, list]] = {}
    sat: dict[float, float] = {}
    for r in rows:
        f = _num(r["exposure_factor"])
        xs, ys = series.setdefault(r["extractor"], ([], []))
        xs.append(f)
        ys.append(_num(r["rms_px"]))
        sat[f] = _num(r["saturated_fraction"])
    fx = np.array(sorted(sat))
    return _figure(
        f"{name}-exposure",
        f"{name}: exposure sweep",
        figures.line_plot(
            {n: (np.array(x), np.array(y)) for n, (x, y) in series.items()},
            xlabel="exposure factor",
            ylabel="rms error (px)",
            title=f"{name}: error against exposure",
            twin=("saturated share", fx, np.array([sat[f] for f in fx])),
            logx=True,
            logy=True,
            markers=True,
            size=(9.0, 4.0),
        ),
    )


_EXPERIMENT_FIGURES = (("repeatability.csv", _repeatability_figure), ("exposure.csv", _exposure_figure))


def _experiments_section(doc: _Document, results_dir: Path) -> None:
    doc.heading(2, "Experiments: repeatability and exposure")
    root = results_dir / "experiments"
    folders = sorted(p for p in root.iterdir() if p.is_dir()) if root.is_dir() else []
    found = False
    for folder in folders:
        items = []
        for file_name, build in _EXPERIMENT_FIGURES:
            path = folder / file_name
            if not path.is_file():
                continue
            try:
                items.append(build(folder.name, _read_csv(path)))
            except (KeyError, ValueError, OSError) as exc:
                doc.note(
                    f"{path.relative_to(results_dir)} unreadable ({type(exc).__name__}: {exc}); left out."
                )
        if items:
            found = True
            doc.heading(3, folder.name)
            doc.figure_row(items)
            rep = folder / "repeatability.csv"
            if rep.is_file() and "speckle" in rep.read_text().partition("\n")[0].split(","):
                from bench.pipeline.experiments.catalog import SPECKLE_NOTE

                doc.text(SPECKLE_NOTE)
    if not found:
        doc.note(
            "No experiment tables (experiments/<scene>/repeatability.csv, exposure.csv from "
            "`laserbench experiment NAME SCENE --out RESULTS/experiments`): plots left out."
        )


def _perf_section(doc: _Document, results_dir: Path) -> None:
    path = results_dir / "perf" / "perf.json"
    doc.heading(2, "Time against error (perf)")
    try:
        data = _read_json(path)
    except (ReportError, OSError) as exc:
        doc.note(f"{exc}: Pareto plot left out.")
        return
    entries = data.get("extractors", []) if isinstance(data, dict) else []
    entries = [e for e in entries if isinstance(e, dict)] if isinstance(entries, list) else []
    if not entries:
        doc.note(f"{path.relative_to(results_dir)} lists no extractors: Pareto plot left out.")
        return

    def label(e):
        return f"{e.get('name')} ({e['dtype']})" if e.get("dtype") else str(e.get("name"))

    series = {
        "normal columns": [(label(e), e.get("ms_per_frame"), e.get("rms_normal_px")) for e in entries],
        "saturated columns": [(label(e), e.get("ms_per_frame"), e.get("rms_saturated_px")) for e in entries],
    }
    floor = data.get("crlb_px") if isinstance(data.get("crlb_px"), int | float) else None
    if floor is None:
        # crlb_ratio = rms / CRLB, so each entry implies the bound; they share one frame set.
        implied = [
            e["rms_normal_px"] / e["crlb_ratio"]
            for e in entries
            if figures._positive(e.get("rms_normal_px")) and figures._positive(e.get("crlb_ratio"))
        ]
        floor = float(np.median(implied)) if implied else None
    if floor is None:
        doc.note("perf.json gives no Cramér-Rao bound (no crlb_px or crlb_ratio): no CRLB line.")
    doc.figure_row(
        [
            _figure(
                "perf-pareto",
                "time against error (perf.json)",
                figures.pareto(
                    series,
                    floor=("CRLB", floor) if floor is not None else None,
                    title="Time against rms error, normal and saturated columns (perf.json)",
                ),
            )
        ]
    )


def _plain(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.6g}"
    if isinstance(v, dict):
        return ", ".join(f"{k} {_plain(x)}" for k, x in v.items() if x not in (None, ""))
    return str(v)


def _provenance_section(doc: _Document, scenes: Sequence[SceneResults], results_dir: Path) -> None:
    import matplotlib

    from bench.pipeline.frames.frame import versions
    from bench.pipeline.jobs.suite import git_commit

    doc.heading(2, "Provenance")
    fields = [
        ("scene hash", lambda s: s.provenance.get("scene_hash", s.meta.get("scene_hash"))),
        ("kind", lambda s: s.meta.get("kind")),
        ("seed", lambda s: s.provenance.get("seed", s.meta.get("seed"))),
        ("spp", lambda s: s.provenance.get("spp", s.meta.get("spp"))),
        ("variant", lambda s: s.provenance.get("variant", s.meta.get("variant"))),
        ("frame", lambda s: f"{s.image.shape[1]} x {s.image.shape[0]} px, {s.meta.get('bits', '?')} bit"),
        ("render (s)", lambda s: (s.meta.get("timings_s") or {}).get("render")),
        ("commit (scores)", lambda s: s.provenance.get("commit")),
        ("machine", lambda s: s.provenance.get("machine")),
    ]
    keys = sorted({k for s in scenes for k in (s.provenance.get("versions") or s.meta.get("versions") or {})})
    for k in keys:
        fields.append(
            (k, lambda s, k=k: (s.provenance.get("versions") or s.meta.get("versions") or {}).get(k))
        )
    cells = [[label] + [_plain(get(s)) for s in scenes] for label, get in fields]
    doc.table(_Table(["field"] + [s.name for s in scenes], cells))
    for folder in _scan_dirs(results_dir):
        p = folder / "scan_scores.json"
        try:
            data = _read_json(p) if p.is_file() else None
        except ReportError:
            data = None  # already noted in the scan section
        if isinstance(data, dict):
            keys = ("scene", "scene_hash", "extractor", "frames", "step_mm", "versions")
            info = {k: data[k] for k in keys if k in data}
            doc.text(
                f"`{p.relative_to(results_dir).as_posix()}`: "
                + "; ".join(f"{k}: {_plain(v)}" for k, v in info.items())
            )
    for extra in ("perf/perf.json",):
        p = results_dir / extra
        if p.is_file():
            try:
                data = _read_json(p)
            except ReportError:
                data = None  # already noted in its own section
            if isinstance(data, dict):
                info = {k: data[k] for k in ("machine", "versions", "commit", "device") if k in data}
                if info:
                    doc.text(f"`{extra}`: " + "; ".join(f"{k}: {_plain(v)}" for k, v in info.items()))
    here = versions()
    doc.text(
        f"Report built by laserbench {here.get('laserbench')} (commit {git_commit() or 'unknown'}), "
        f"matplotlib {matplotlib.__version__}, numpy {here.get('numpy')}, Python {here.get('python')}; "
        "per-column rows recomputed from each scene's frame.png."
    )


# ---------------------------------------------------------------------------------- renderers

_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",sans-serif;margin:24px auto;max-width:1360px;
color:#222;padding:0 16px}
h1{font-size:1.6em}h2{border-bottom:2px solid #ccc;padding-bottom:4px;margin-top:2em}h3{margin-top:1.4em}
table{border-collapse:collapse;margin:8px 0 16px;font-size:13px}
th,td{border:1px solid #ccc;padding:3px 7px}th{background:#f2f2f2}
td.num{text-align:right;font-variant-numeric:tabular-nums}
td.best{font-weight:bold;background:#d9f2d9}
.figs{display:flex;flex-wrap:wrap;gap:16px;align-items:flex-start}
figure{margin:0}figure img{max-width:100%;height:auto;border:1px solid #ddd;display:block}
figcaption{font-size:12px;color:#555;max-width:640px}
.note{background:#fff6d6;border-left:4px solid #e0b000;padding:6px 10px;margin:8px 0;font-size:14px}
code{background:#f4f4f4;padding:0 3px}
"""


def _inline(text: str) -> str:
    """Escape for HTML, turning `code` spans into <code>."""
    parts = html.escape(text).split("`")
    return "".join(f"<code>{p}</code>" if i % 2 else p for i, p in enumerate(parts))


def _render_html(doc: _Document, title: str) -> str:
    out = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
    ]
    for kind, payload in doc.blocks:
        if kind.startswith("h"):
            out.append(f"<{kind}>{_inline(payload)}</{kind}>")
        elif kind == "p":
            out.append(f"<p>{_inline(payload)}</p>")
        elif kind == "note":
            out.append(f'<p class="note">{_inline(payload)}</p>')
        elif kind == "table":
            out.append("<table><thead><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in payload.header))
            out.append("</tr></thead><tbody>")
            for i, row in enumerate(payload.cells):
                tds = []
                for j, cell in enumerate(row):
                    cls = [
                        c for c, on in (("num", j in payload.numeric), ("best", (i, j) in payload.best)) if on
                    ]
                    attr = f' class="{" ".join(cls)}"' if cls else ""
                    tds.append(f"<td{attr}>{html.escape(cell)}</td>")
                out.append("<tr>" + "".join(tds) + "</tr>")
            out.append("</tbody></table>")
        elif kind == "figures":
            out.append('<div class="figs">')
            for f in payload:
                data = base64.b64encode(f.png).decode("ascii")
                cap = html.escape(f.title + (f". {f.caption}" if f.caption else ""))
                out.append(
                    f'<figure id="fig-{f.key}"><img alt="{html.escape(f.title)}" '
                    f'src="data:image/png;base64,{data}"><figcaption>{cap}</figcaption></figure>'
                )
            out.append("</div>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"


def _render_markdown(doc: _Document, title: str, figure_dir: str) -> str:
    out = [f"# {title}", ""]
    for kind, payload in doc.blocks:
        if kind.startswith("h"):
            out += ["#" * int(kind[1]) + " " + markdown.text(payload), ""]
        elif kind == "p":
            out += [markdown.text(payload), ""]
        elif kind == "note":
            out += [f"> **Note:** {markdown.text(payload)}", ""]
        elif kind == "table":
            out.append(
                markdown.table(payload.header, payload.cells, numeric=payload.numeric, bold=payload.best)
            )
        elif kind == "figures":
            for f in payload:
                alt = markdown.text(f.title).replace("[", "\\[").replace("]", "\\]")
                out.append(f"![{alt}]({figure_dir}/{f.key}.png)")
                if f.caption:
                    out.append(f"*{markdown.text(f.caption)}*")
                out.append("")
    return "\n".join(out) + "\n"


# -------------------------------------------------------------------------------------- entry


def write_report(results_dir: str | Path) -> list[Path]:
    """Write ``report.html`` (self-contained), ``report.md`` and ``figures/*.png`` into a results folder.

    Parameters
    ----------
    results_dir : str or Path
        Folder written by ``laserbench run`` (scene subfolders with ``scores.csv``).

    Returns
    -------
    list of Path
        ``[report.html, report.md]``; the figures are in ``results_dir/figures/``.

    Raises
    ------
    ReportError
        The folder is missing or holds no scene with ``scores.csv``, or a scene's files are unreadable.
    """

    root = Path(results_dir)
    if not root.is_dir():
        raise ReportError(f"results_dir {str(root)!r} is not a folder")
    scenes = [load_scene(p) for p in find_scenes(root)]
    if not scenes:
        raise ReportError(
            f"results_dir {str(root)!r} holds no scene folder with scores.csv (run `laserbench run`)"
        )
    perf = (root / "perf" / "perf.json").is_file()

    from bench.reporting import summary

    scenes = summary.order_scenes(scenes)
    doc = _Document()
    doc.text(
        f"Laser-line extractors compared on {len(scenes)} scene(s): {', '.join(s.name for s in scenes)}. "
        "Row coordinates have pixel centres at integers; missing data is never interpolated."
    )
    # Matplotlib's advice (an empty legend, a log axis with nothing positive, an all-NaN plot) is
    # about figures the data makes empty, which the report states in words: not for the user's stderr.
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=UserWarning, module=r"matplotlib(\..*)?$")
        warnings.filterwarnings("ignore", category=UserWarning, module=r"bench\.reporting\..*")
        warnings.filterwarnings("ignore", category=RuntimeWarning, module=r"(numpy|matplotlib)(\..*)?$")
        summary.summary_section(doc, sys.modules[__name__], scenes, root)
        for scene in scenes:
            _scene_section(doc, scene, read_columns(scene), pareto_here=not perf)
        _scan_section(doc, root)
        _experiments_section(doc, root)
        if perf:
            _perf_section(doc, root)
        _provenance_section(doc, scenes, root)

    fig_dir = root / "figures"
    fig_dir.mkdir(exist_ok=True)
    written = set()
    for f in doc.figures:
        fileio._write_bytes_atomic(fig_dir / f"{f.key}.png", f.png)
        written.add(f"{f.key}.png")
    for stale in fig_dir.glob("*.png"):
        if stale.name not in written:
            stale.unlink()
    title = "laserbench: extractor comparison"
    html_path = fileio.write_text(root / "report.html", _render_html(doc, title))
    md_path = fileio.write_text(root / "report.md", _render_markdown(doc, title, "figures"))
    return [html_path, md_path]
