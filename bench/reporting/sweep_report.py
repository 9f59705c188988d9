"""A sweep's report: error against each swept parameter per extractor (seed spread as a band) and
time against error over the whole sweep.

Writes ``OUT/report.html`` (figures embedded), ``OUT/report.md`` and ``OUT/figures/*.png`` beside
``sweep.csv``, with the page layer of :mod:`bench.reporting.document`. Only the ``normal`` segment is
plotted (valid, unsaturated columns: the error the swept value acts on); cells that failed or
reported no line leave gaps, never interpolated points.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from bench import markdown
from bench.reporting.document import Document, Table, make_figure, write_pages

#: Error column plotted against the parameters, and its label.
ERROR_COLUMN = "mean_abs_px"
ERROR_LABEL = "mean |error| (px), normal columns"


def _number(value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return math.nan
    return v


def _axis_positions(values: Sequence[Any]) -> tuple[list[Any], np.ndarray, bool]:
    """Sorted distinct values of a parameter and their x positions (numeric, else categorical)."""
    distinct = list(dict.fromkeys(values))
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in distinct):
        distinct.sort()
        return distinct, np.array(distinct, dtype=np.float64), True
    return distinct, np.arange(len(distinct), dtype=np.float64), False


def error_vs_parameter(rows: Sequence[Mapping[str, Any]], parameter: str) -> dict[str, dict[str, np.ndarray]]:
    """Per extractor: x values, mean error over seeds, and the seeds' min and max.

    For each value of ``parameter`` and each seed the error is averaged over the other swept
    parameters; the line is the mean of those per-seed values, the band their min..max.

    Returns
    -------
    dict of extractor -> {"values": list, "x": (K,), "mean": (K,), "low": (K,), "high": (K,)} (px)
    """
    normal = [r for r in rows if r.get("segment") == "normal"]
    values, x, _ = _axis_positions([r[parameter] for r in normal])
    out = {}
    for name in dict.fromkeys(r["extractor"] for r in normal):
        per = defaultdict(lambda: defaultdict(list))  # value index -> seed -> errors
        for r in normal:
            if r["extractor"] == name:
                e = _number(r.get(ERROR_COLUMN))
                if math.isfinite(e):
                    per[values.index(r[parameter])][r["seed"]].append(e)
        mean, low, high = (np.full(len(values), np.nan) for _ in range(3))
        for i in range(len(values)):
            seeds = [float(np.mean(v)) for v in per[i].values() if v]
            if seeds:
                mean[i], low[i], high[i] = np.mean(seeds), np.min(seeds), np.max(seeds)
        out[name] = {"values": values, "x": x, "mean": mean, "low": low, "high": high}
    return out


def _band_figure(parameter: str, series: Mapping[str, Mapping[str, Any]]) -> Figure:
    fig = Figure(figsize=(7.5, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    values, numeric = None, True
    for i, (name, s) in enumerate(series.items()):
        colour = f"C{i % 10}"
        ax.fill_between(s["x"], s["low"], s["high"], color=colour, alpha=0.2, linewidth=0)
        ax.plot(s["x"], s["mean"], "o-", color=colour, label=name, markersize=4)
        values = s["values"]
        numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)
    if values is not None and not numeric:
        ax.set_xticks(np.arange(len(values)), [str(v) for v in values])
    ax.set_xlabel(parameter)
    ax.set_ylabel(ERROR_LABEL)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def time_vs_error(rows: Sequence[Mapping[str, Any]]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per extractor, every cell's (ms per frame, mean |error| px) on the normal columns."""
    out: dict[str, list] = defaultdict(list)
    for r in rows:
        if r.get("segment") == "normal":
            t, e = _number(r.get("ms_per_frame")), _number(r.get(ERROR_COLUMN))
            if math.isfinite(t) and math.isfinite(e) and t > 0 and e > 0:
                out[r["extractor"]].append((t, e))
    return {k: (np.array([p[0] for p in v]), np.array([p[1] for p in v])) for k, v in out.items()}


def _scatter_figure(points: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> Figure:
    fig = Figure(figsize=(7.5, 4.6), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    for i, (name, (t, e)) in enumerate(points.items()):
        ax.scatter(t, e, s=16, alpha=0.7, color=f"C{i % 10}", label=f"{name} ({t.size} cells)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("extraction time per frame (ms, median of the cell's calls)")
    ax.set_ylabel(ERROR_LABEL)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return fig


def _summary_table(rows: Sequence[Mapping[str, Any]]) -> Table:
    """Per extractor over the normal segment: cells with a line, mean/min/max error, median ms."""
    by = defaultdict(list)
    for r in rows:
        if r.get("segment") == "normal":
            by[r["extractor"]].append(r)
    cells = []
    for name, rs in by.items():
        e = np.array([_number(r.get(ERROR_COLUMN)) for r in rs])
        t = np.array([_number(r.get("ms_per_frame")) for r in rs])
        ok = np.isfinite(e)
        fin = np.isfinite(t)

        def fmt(v, d=3):
            return "" if not math.isfinite(v) else f"{v:.{d}f}"

        cells.append(
            [
                name,
                f"{int(ok.sum())}/{len(rs)}",
                fmt(float(e[ok].mean())) if ok.any() else "",
                fmt(float(e[ok].min())) if ok.any() else "",
                fmt(float(e[ok].max())) if ok.any() else "",
                fmt(float(np.median(t[fin])), 2) if fin.any() else "",
            ]
        )
    header = ["extractor", "cells with a line", "mean error px", "min px", "max px", "median ms"]
    return Table(header=header, cells=cells, numeric={1, 2, 3, 4, 5})


def write_sweep_report(out: str | Path, rows: Sequence[Mapping[str, Any]], summary: Mapping) -> list[Path]:
    """Write ``report.html``, ``report.md`` and ``figures/`` for one sweep folder; returns the pages."""
    out = Path(out)
    cells = summary["cells"]
    doc = Document()
    doc.text(
        f"Sweep of {cells['total']} cells ({cells['failed']} failed) over "
        f"{', '.join(f'`{p}`' for p in summary['swept']) or 'seeds only'}; extractors: "
        f"{', '.join(f'`{e}`' for e in summary['extractors'])}. Table: `sweep.csv` / `sweep.parquet`, "
        "one row per cell, extractor and segment."
    )
    if summary.get("failed"):
        first = summary["failed"][0]
        doc.note(
            f"{cells['failed']} cell(s) failed; first: {markdown.name(first['cell'])}: "
            f"{markdown.name(first['error'])}"
        )
    doc.heading(2, "Summary (normal columns)")
    doc.table(_summary_table(rows))
    items = []
    for parameter in summary["swept"]:
        series = error_vs_parameter(rows, parameter)
        if series:
            items.append(
                make_figure(
                    f"sweep_error_vs_{parameter}",
                    f"Error against {parameter}",
                    _band_figure(parameter, series),
                    "Line: mean over seeds of the error averaged over the other swept parameters; "
                    "band: min..max of the per-seed values.",
                )
            )
    points = time_vs_error(rows)
    if points:
        items.append(
            make_figure(
                "sweep_time_vs_error",
                "Time against error",
                _scatter_figure(points),
                "Every cell of the sweep, one point per extractor and cell.",
            )
        )
    doc.heading(2, "Figures")
    doc.figure_row(items)
    return write_pages(out, doc, f"laserbench sweep: {Path(summary['spec']['path']).name}")


__all__ = ["error_vs_parameter", "time_vs_error", "write_sweep_report"]
