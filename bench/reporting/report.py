"""Extractor comparison report: one self-contained HTML page and a Markdown page with PNG figures.

:func:`write_report` reads a results folder written by ``laserbench run`` (``<scene>/frame.png``,
``truth.csv``, ``calibration.json``, ``meta.json``, ``scores.csv``, ``scores.json``, ``rows.csv``)
plus what other commands may have left beside it, and writes

``report.html``   every figure embedded as a base64 ``data:image/png`` URI, no external reference
``report.md``     the same content, figures linked as ``figures/<name>.png``
``figures/``      the PNGs (rewritten each time; stale ones removed)

Optional inputs (a note in the report when absent, never an error):
``scan/`` (or ``scan/<name>/``) from ``laserbench scan``: ``range.png`` + ``range.json``,
``truth_range.exr``, ``scan_scores.json``; ``experiments/<scene>/repeatability.csv`` and
``exposure.csv`` from ``laserbench experiment``; ``perf/perf.json`` from ``laserbench perf``.

The per-column figures draw the rows ``run`` wrote into ``rows.csv``: the report never runs an
extractor (a scene without ``rows.csv`` gets a note instead of those figures).

This module only assembles the page: reading the folder is :mod:`bench.reporting.results`, the
page layer :mod:`bench.reporting.document`, and each section one module of
:mod:`bench.reporting.sections`.
"""

from __future__ import annotations

import warnings
from pathlib import Path

from bench import markdown
from bench.metrics.derived import column_errors, true_top_heights
from bench.reporting.document import Document, write_pages
from bench.reporting.results import (
    ColumnLine,
    ReportError,
    SceneResults,
    find_scenes,
    load_scene,
    read_columns,
)
from bench.reporting.sections.experiments import experiments_section
from bench.reporting.sections.perf import perf_section
from bench.reporting.sections.provenance import provenance_section
from bench.reporting.sections.scan import scan_section
from bench.reporting.sections.scene import pick_sections, profile_data, scene_section
from bench.reporting.sections.score_table import TABLE_COLUMNS, best_cells
from bench.reporting.sections.summary import order_scenes, summary_section

__all__ = [
    "TABLE_COLUMNS",
    "TITLE",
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

#: The page title.
TITLE = "laserbench: extractor comparison"


def build_document(root: Path, scenes: list[SceneResults]) -> Document:
    """Every section of the report in page order (``scenes`` already in report order)."""
    perf = (root / "perf" / "perf.json").is_file()
    doc = Document()
    doc.text(
        f"Laser-line extractors compared on {len(scenes)} scene(s): "
        f"{', '.join(markdown.name(s.name) for s in scenes)}. "
        "Row coordinates have pixel centres at integers; missing data is never interpolated."
    )
    # Matplotlib's advice (an empty legend, a log axis with nothing positive, an all-NaN plot) is
    # about figures the data makes empty, which the report states in words: not for the user's stderr.
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=UserWarning, module=r"matplotlib(\..*)?$")
        warnings.filterwarnings("ignore", category=UserWarning, module=r"bench\.reporting\..*")
        warnings.filterwarnings("ignore", category=RuntimeWarning, module=r"(numpy|matplotlib)(\..*)?$")
        summary_section(doc, scenes, root)
        for scene in scenes:
            # With perf.json the Pareto plot comes from it (perf section), not from scores.csv.
            scene_section(doc, scene, read_columns(scene), pareto_here=not perf)
        scan_section(doc, root)
        experiments_section(doc, root)
        if perf:
            perf_section(doc, root)
        provenance_section(doc, scenes, root)
    return doc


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
    doc = build_document(root, order_scenes(scenes))
    return write_pages(root, doc, TITLE, drop_stale_figures=True)
