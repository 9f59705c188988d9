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
``x_mm``       the point's x along the laser line through the same calibration, mm (x belongs to
               the point: perspective makes mm per column change with height); empty without one
``sigma_mm``   ``profiles.csv`` with a calibration only: the predicted 1-sigma height uncertainty,
               mm (``bench.metrics.frame_sigma``); empty where no model holds

An extractor that did not finish (status other than ``ok``) has no lines here: its status and
reason are in ``scores.json`` / the console. Missing values stay empty, never interpolated.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

ROW_COLUMNS = ("col", "extractor", "row", "width", "peak", "valid", "height_mm", "x_mm")
#: The column ``extract`` adds with a calibration (after ``x_mm``).
SIGMA_COLUMN = "sigma_mm"
#: The columns that need a calibration.
METRIC_COLUMNS = ("height_mm", "x_mm")


def _metric(calibration, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(height_mm, x_mm) of every column's row through ``calibration`` (NaN without one)."""
    if calibration is None:
        nan = np.full(rows.size, np.nan)
        return nan, nan
    x, z = calibration.to_plane(np.arange(rows.size, dtype=np.float64), rows)
    return np.asarray(z, dtype=np.float64), np.asarray(x, dtype=np.float64)


def line_records(extractor: str, line, calibration=None, *, image: str | None = None) -> Iterable[list]:
    """One record per column of a ``LineResult`` (``ROW_COLUMNS`` order, ``image`` first if given).

    ``calibration`` maps (col, row) px to the laser plane (``to_plane(cols, rows) -> (x_mm,
    height_mm)``); None leaves ``height_mm`` and ``x_mm`` empty.
    """
    rows = np.asarray(line.rows, dtype=np.float64)
    valid = np.isfinite(rows)
    peak = np.where(valid, np.asarray(line.peak, dtype=np.float64), np.nan)
    width = np.full(rows.size, np.nan) if line.width is None else np.asarray(line.width, dtype=np.float64)
    width = np.where(valid, width, np.nan)
    height, x = _metric(calibration, rows)
    lead = [] if image is None else [image]
    for c in range(rows.size):
        yield [*lead, c, extractor, rows[c], width[c], peak[c], bool(valid[c]), height[c], x[c]]


def _cells(values: np.ndarray) -> list[str]:
    """Floats as ``bench.fileio`` writes them (shortest exact repr, NaN empty), in one pass."""
    return [repr(v) if v == v else "" for v in values.tolist()]


def _csv_text(text: str) -> str:
    """A text cell, quoted the way the csv module quotes it when it needs to be."""
    if any(ch in text for ch in ',"\n\r'):
        return '"' + text.replace('"', '""') + '"'
    return text


def rows_text(
    lines: Mapping[str, object],
    calibration=None,
    *,
    image: str | None = None,
    header: bool = True,
    with_height: bool = True,
    sigma: Mapping[str, np.ndarray] | None = None,
) -> str:
    """CSV text of one frame's lines (see :func:`write_rows`); ``header=False`` for appending the
    next image's lines, ``with_height=False`` drops the ``height_mm`` and ``x_mm`` columns;
    ``sigma`` (extractor -> (W,) mm, NaN none) adds a ``sigma_mm`` column after them.

    Same cells as :func:`line_records` through ``bench.fileio.write_csv_rows``, formatted column
    by column: the per-cell path costs ~0.3 s for 9 extractors x 640 columns, which every ``run``
    would pay (measured 288 ms against 33 ms, byte-identical output).
    """
    kept = ROW_COLUMNS if with_height else ROW_COLUMNS[: -len(METRIC_COLUMNS)]
    with_sigma = with_height and sigma is not None
    names = (("image",) if image is not None else ()) + kept + ((SIGMA_COLUMN,) if with_sigma else ())
    out = [",".join(names)] if header else []
    lead = "" if image is None else _csv_text(image) + ","
    for name, line in lines.items():
        if line is None:
            continue
        rows = np.asarray(line.rows, dtype=np.float64)
        valid = np.isfinite(rows)
        peak = np.where(valid, np.asarray(line.peak, dtype=np.float64), np.nan)
        width = np.full(rows.size, np.nan) if line.width is None else np.asarray(line.width, dtype=np.float64)
        width = np.where(valid, width, np.nan)
        cols = np.arange(rows.size)
        label = _csv_text(name)
        cells = zip(
            cols.tolist(),
            _cells(rows),
            _cells(width),
            _cells(peak),
            ("1" if x else "0" for x in valid.tolist()),
            strict=True,
        )
        if with_sigma:
            height, x = _metric(calibration, rows)
            s = np.asarray(sigma.get(name, np.full(rows.size, np.nan)), dtype=np.float64)
            out += [
                f"{lead}{c},{label},{r},{w},{p},{v},{h},{xm},{sm}"
                for (c, r, w, p, v), h, xm, sm in zip(
                    cells, _cells(height), _cells(x), _cells(s), strict=True
                )
            ]
        elif with_height:
            height, x = _metric(calibration, rows)
            out += [
                f"{lead}{c},{label},{r},{w},{p},{v},{h},{xm}"
                for (c, r, w, p, v), h, xm in zip(cells, _cells(height), _cells(x), strict=True)
            ]
        else:
            out += [f"{lead}{c},{label},{r},{w},{p},{v}" for c, r, w, p, v in cells]
    return "".join(line + "\n" for line in out)


def write_rows(
    path: str | os.PathLike, lines: Mapping[str, object], calibration=None, *, image: str | None = None
) -> Path:
    """Write ``rows.csv`` for one frame: ``lines`` maps extractor name -> LineResult or None
    (None: the extractor did not finish; it gets no lines). Atomic."""
    from bench.fileio import write_text

    return write_text(path, rows_text(lines, calibration, image=image))


def read_rows(path: str | os.PathLike, width: int) -> dict[str, np.ndarray]:
    """``rows.csv`` back as ``{extractor: (width,) float64 rows, NaN where no line}``, in file
    order. ValueError naming the file and line on a malformed table."""
    import csv

    out: dict[str, np.ndarray] = {}
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        missing = {"col", "extractor", "row"} - set(reader.fieldnames or ())
        if missing:
            raise ValueError(f"{path}: rows table lacks column(s) {sorted(missing)}")
        for n, rec in enumerate(reader, start=2):
            try:
                col = int(rec["col"])
                row = float(rec["row"]) if rec["row"] not in ("", None) else np.nan
            except ValueError:
                raise ValueError(
                    f"{path}:{n}: col/row must be numbers, got {rec['col']!r}, {rec['row']!r}"
                ) from None
            if not 0 <= col < width:
                raise ValueError(f"{path}:{n}: column {col} outside the frame's {width} columns")
            out.setdefault(rec["extractor"], np.full(width, np.nan))[col] = row
    return out
