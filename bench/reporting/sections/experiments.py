"""The experiments section: repeatability over noise seeds and the exposure sweep, per scene.

Reads ``experiments/<scene>/repeatability.csv`` and ``exposure.csv`` (from ``laserbench
experiment``); an unreadable table becomes a note naming it.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from bench.reporting import figures
from bench.reporting.document import Document, Figure, make_figure
from bench.reporting.results import number, read_csv

__all__ = ["experiments_section"]


def _repeatability_figure(name: str, rows: list[dict[str, str]]) -> Figure:
    names = list(dict.fromkeys(r["extractor"] for r in rows))
    # (speckle, peak) groups; tables written before the speckle column are one mode ("").
    groups = list(dict.fromkeys((r.get("speckle", ""), r["peak"]) for r in rows))
    by = {(r["extractor"], r.get("speckle", ""), r["peak"]): number(r["std_px"]) for r in rows}
    return make_figure(
        f"{name}-repeatability",
        f"{name}: repeatability",
        figures.grouped_bars(
            names,
            {
                f"peak {number(p):g} counts" + (f", {sp} speckle" if sp else ""): [
                    by.get((n, sp, p), math.nan) for n in names
                ]
                for sp, p in groups
            },
            ylabel="row std over seeds (px)",
            title=f"{name}: repeatability on flat belt columns",
        ),
    )


def _exposure_figure(name: str, rows: list[dict[str, str]]) -> Figure:
    series: dict[str, tuple[list, list]] = {}
    sat: dict[float, float] = {}
    for r in rows:
        f = number(r["exposure_factor"])
        xs, ys = series.setdefault(r["extractor"], ([], []))
        xs.append(f)
        ys.append(number(r["rms_px"]))
        sat[f] = number(r["saturated_fraction"])
    fx = np.array(sorted(sat))
    return make_figure(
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


def experiments_section(doc: Document, results_dir: Path) -> None:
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
                items.append(build(folder.name, read_csv(path)))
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
