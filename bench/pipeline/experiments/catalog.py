"""The registry of the one-frame experiments and the one function that runs any of them.

Each experiment lives in its own module and writes ``<name>.csv`` and ``<name>.md`` (a Markdown
table with a paragraph on what was measured and how) into an output folder, every file atomically
through :mod:`bench.fileio`:

``segments`` (:mod:`~bench.pipeline.experiments.segments`)
    The suite's per-segment score table (``segments.csv``) plus true vs measured heights at the two
    highest objects' tops (``segments_heights.csv``).
``repeatability`` (:mod:`~bench.pipeline.experiments.repeatability`)
    Std of the extracted row over sensor-noise seeds on flat belt columns, at two peak levels, with
    the speckle redrawn per seed (``fresh``) and frozen.
``exposure`` (:mod:`~bench.pipeline.experiments.exposure`)
    Errors vs an exposure scale factor from under-exposed to heavily saturated.

What they share (re-exposure, sweep-engine cells, Markdown pieces) is in
:mod:`~bench.pipeline.experiments.cells`. :data:`REGISTRY` lists each experiment with its keyword
options (name -> default, read from its function's signature), for the CLI's sub-commands.
The textbook chapter (:mod:`~bench.pipeline.experiments.chapter`) and the triangulation-angle
trade-off of a designed sensor (:mod:`~bench.pipeline.experiments.tradeoff`, a part instead of a
frame: ``run_tradeoff``) have their own entry points.
"""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from bench import fileio
from bench.metrics import score
from bench.pipeline.experiments.cells import FIRST_SEED, SPECKLE_SEED
from bench.pipeline.experiments.exposure import (
    CLIP_TOLERANCE,
    EXPOSURE_COLUMNS,
    MIN_VALID_RATE_FOR_BEST,
    PEAK_RADIUS_PX,
    exposure_cell,
    exposure_experiment,
    exposure_markdown,
    exposure_summary,
)
from bench.pipeline.experiments.repeatability import (
    FLAT_HEIGHT_MM,
    FLAT_NEIGHBOURS,
    REPEATABILITY_COLUMNS,
    SPECKLE_MODES,
    SPECKLE_NOTE,
    flat_columns,
    repeatability_cell,
    repeatability_experiment,
    repeatability_markdown,
)
from bench.pipeline.experiments.segments import (
    HEIGHT_COLUMNS,
    OBJECT_HEIGHT_MM,
    TOP_HALF_WINDOW,
    find_objects,
    segments_experiment,
    segments_markdown,
)
from bench.pipeline.frames.frame import Frame

__all__ = [
    "CLIP_TOLERANCE",
    "EXPERIMENTS",
    "EXPOSURE_COLUMNS",
    "FIRST_SEED",
    "FLAT_HEIGHT_MM",
    "FLAT_NEIGHBOURS",
    "HEIGHT_COLUMNS",
    "MIN_VALID_RATE_FOR_BEST",
    "OBJECT_HEIGHT_MM",
    "PEAK_RADIUS_PX",
    "REGISTRY",
    "REPEATABILITY_COLUMNS",
    "SPECKLE_MODES",
    "SPECKLE_NOTE",
    "SPECKLE_SEED",
    "TOP_HALF_WINDOW",
    "Experiment",
    "exposure_cell",
    "exposure_experiment",
    "exposure_summary",
    "find_objects",
    "flat_columns",
    "repeatability_cell",
    "repeatability_experiment",
    "run_experiment",
    "run_experiment_tables",
    "segments_experiment",
]


@dataclasses.dataclass(frozen=True)
class Experiment:
    """One experiment of the registry.

    Attributes
    ----------
    name : str
        Its name on the command line and the stem of its Markdown file.
    summary : str
        One line: what it measures.
    measure : callable
        ``measure(frame, names, **options) -> {table stem: rows}``; stems starting with ``_`` are
        notes for the Markdown (failures, modes), not tables.
    markdown : callable
        ``markdown(frame, tables) -> str``, the text of ``<name>.md``.
    columns : mapping of str -> tuple of str
        CSV columns of every table it writes, by file stem.
    """

    name: str
    summary: str
    measure: Callable[..., dict]
    markdown: Callable[[Frame, Mapping], str]
    columns: Mapping[str, tuple[str, ...]]

    @property
    def options(self) -> dict[str, Any]:
        """Keyword options of :attr:`measure` with their defaults (``client`` included)."""
        params = inspect.signature(self.measure).parameters
        return {k: p.default for k, p in params.items() if k not in ("frame", "names")}


REGISTRY: dict[str, Experiment] = {
    e.name: e
    for e in (
        Experiment(
            "segments",
            "per-segment scores and heights at the object tops",
            segments_experiment,
            segments_markdown,
            {"segments": score.SCORE_COLUMNS, "segments_heights": HEIGHT_COLUMNS},
        ),
        Experiment(
            "repeatability",
            "row std over sensor-noise seeds on flat belt columns, fresh and frozen speckle",
            repeatability_experiment,
            repeatability_markdown,
            {"repeatability": REPEATABILITY_COLUMNS},
        ),
        Experiment(
            "exposure",
            "errors vs an exposure scale factor, under-exposed to saturated",
            exposure_experiment,
            exposure_markdown,
            {"exposure": EXPOSURE_COLUMNS},
        ),
    )
}
#: The experiments' names, in registry order.
EXPERIMENTS = tuple(REGISTRY)


def run_experiment_tables(
    name: str, frame: Frame, names: Sequence[str], out_dir: str | Path, **options
) -> dict[str, list[dict[str, Any]]]:
    """Run experiment ``name`` and write its files; returns every table by file stem.

    ``segments`` gives ``segments`` and ``segments_heights``; the others one table named like the
    experiment. ``options`` go to the experiment function (e.g. ``n_seeds``, ``n_columns``).
    """
    if name not in REGISTRY:
        raise ValueError(f"unknown experiment {name!r}; known: {', '.join(EXPERIMENTS)}")
    if not isinstance(frame, Frame):
        raise ValueError(
            f"run_experiment: frame must be a bench.pipeline.frames.frame.Frame, got {type(frame).__name__}"
        )
    names = list(names) if not isinstance(names, str) else [names]
    if not names or not all(isinstance(n, str) and n for n in names):
        raise ValueError(f"run_experiment: names must be a non-empty list of extractor names, got {names!r}")
    names = list(dict.fromkeys(names))
    experiment = REGISTRY[name]
    accepted = list(experiment.options)
    unknown = sorted(set(options) - set(accepted))
    if unknown:
        raise ValueError(
            f"experiment {name!r}: unknown option(s) {unknown}; accepted: {', '.join(accepted) or 'none'}"
        )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tables = experiment.measure(frame, names, **options)
    for stem, rows in tables.items():
        if stem.startswith("_"):
            continue
        columns = experiment.columns[stem]
        fileio.write_csv_rows(out / f"{stem}.csv", columns, [{k: r[k] for k in columns} for r in rows])
    fileio.write_text(out / f"{name}.md", experiment.markdown(frame, tables))
    return {stem: rows for stem, rows in tables.items() if not stem.startswith("_")}


def run_experiment(
    name: str, frame: Frame, names: Sequence[str], out_dir: str | Path, **options
) -> list[dict[str, Any]]:
    """Run experiment ``name`` (one of :data:`EXPERIMENTS`) on ``frame``; write its files; return its rows.

    Parameters
    ----------
    name : str
        ``segments``, ``repeatability`` or ``exposure``.
    frame : Frame
        Rendered frame (its radiance maps are re-exposed; geometry is never re-rendered).
    names : list of str
        Extractor registry names.
    out_dir : str or Path
        Folder for ``<name>.csv`` and ``<name>.md`` (plus ``segments_heights.csv``); created if needed.
    **options
        Passed to the experiment (``REGISTRY[name].options`` lists them with their defaults):
        ``repeatability`` takes ``n_seeds`` (50), ``n_columns`` (100), ``peaks`` ((220, 100)),
        ``speckle`` (("fresh", "frozen")); ``exposure`` takes ``factors`` (13 log-spaced from 0.1
        to 10), ``n_seeds`` (2), ``frozen_speckle`` (True); both take ``client`` (a Dask client).

    Returns
    -------
    list of dict
        The rows of ``<name>.csv`` (for ``segments`` the score rows; the height rows are in
        :func:`run_experiment_tables`'s result and ``segments_heights.csv``).

    Raises
    ------
    ValueError
        Unknown experiment (the message lists :data:`EXPERIMENTS`), bad arguments or options.
    """
    return run_experiment_tables(name, frame, names, out_dir, **options)[name]
