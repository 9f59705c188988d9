"""Per-column extraction results as a table: what every extractor reported in every column.

``rows.csv`` (written by ``run`` beside ``scores.csv``) and ``profiles.csv`` (written by
``extract``, with a leading ``image`` column) hold one line per (extractor, column):

``col``        image column, 0 .. W-1
``extractor``  the extractor as named in the run (``cog``, ``cog[half_width=3]``, ``file.py:f``)
``row``        subpixel row of the line centre, px (pixel centres at integers); empty = no line
``width``      the extractor's line width estimate, px; empty when it gives none
``peak``       line peak, counts; empty when no line
``valid``      1 when the extractor reported a line in this column, else 0
``height_mm``  the row converted through the frame's calibration, mm; empty without one

An extractor that did not finish (status other than ``ok``) has no lines here: its status and
reason are in ``scores.json`` / the console. Missing values stay empty, never interpolated.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

from bench.imageio import write_csv_rows

ROW_COLUMNS = ("col", "extractor", "row", "width", "peak", "valid", "height_mm")


def line_records(extractor: str, line, calibration=None, *, image: str | None = None) -> Iterable[list]:
    """One record per column of a ``LineResult`` (``ROW_COLUMNS`` order, ``image`` first if given).

    ``calibration`` maps (col, row) px to height (``height_mm(cols, rows)``); None leaves
    ``height_mm`` empty.
    """
    rows = np.asarray(line.rows, dtype=np.float64)
    cols = np.arange(rows.size)
    valid = np.isfinite(rows)
    peak = np.where(valid, np.asarray(line.peak, dtype=np.float64), np.nan)
    width = np.full(rows.size, np.nan) if line.width is None else np.asarray(line.width, dtype=np.float64)
    width = np.where(valid, width, np.nan)
    if calibration is not None:
        height = np.asarray(calibration.height_mm(cols.astype(np.float64), rows), dtype=np.float64)
    else:
        height = np.full(rows.size, np.nan)
    lead = [] if image is None else [image]
    for c in range(rows.size):
        yield [*lead, c, extractor, rows[c], width[c], peak[c], bool(valid[c]), height[c]]


def write_rows(
    path: str | os.PathLike, lines: Mapping[str, object], calibration=None, *, image: str | None = None
) -> Path:
    """Write ``rows.csv`` for one frame: ``lines`` maps extractor name -> LineResult or None
    (None: the extractor did not finish; it gets no lines). Atomic."""
    records = []
    for name, line in lines.items():
        if line is not None:
            records.extend(line_records(name, line, calibration, image=image))
    header = (("image",) if image is not None else ()) + ROW_COLUMNS
    return write_csv_rows(path, header, records)
