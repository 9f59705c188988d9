"""Ground truth of a frame: where the laser line truly crosses each image column.

File ``truth.csv``, header exactly ``col,row,height_mm,state,saturated``, one line per crossing.
A column may cross the line more than once (e.g. a vertical wall), and every column has at least
one line: a column with no crossing has a single ``no_target`` line with empty row and height.

States
------
valid
    The laser lights the surface and the camera sees it; ``row`` and ``height_mm`` are finite.
    Judged over the pixel's width: at a shadow or occlusion edge a column whose centre is hidden
    but part of whose width sees the lit line is valid, at the lit part's mean row and height.
laser_shadow
    The surface is under the laser plane but another part blocks the laser (row may be given).
camera_occluded
    The lit point is hidden from the camera (row may be given).
no_target
    The laser plane hits nothing in this column; row and height are empty.
edge
    The sheet's 1/e² width straddles a depth discontinuity (a face across the scan) or an
    occluding contour here (see :mod:`bench.render.step_edges`): part of the beam lights one
    surface, part another, and what the pixel records is neither the centre plane's point nor a
    hole. ``row``/``height_mm`` are the centre plane's valid crossing where it has one; where the
    centre plane's crossing is shadowed or occluded, its row and an empty height.

``saturated`` (0/1) marks valid crossings whose noise-free peak reaches the ADC full scale.

Per-column segments used for scoring: ``normal`` (a valid crossing, none saturated), ``saturated``
(a valid crossing and any valid crossing saturated), ``shadowed`` (no valid crossing and a
``laser_shadow`` or ``camera_occluded`` one), ``edge`` (an ``edge`` crossing: scored apart, never
counted as a false or filled hole). ``no_target``-only columns belong to no segment.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import os
from pathlib import Path

import numpy as np

from bench.fileio import write_csv_columns

__all__ = ["HEADER", "SEGMENTS", "STATES", "TruthTable"]

HEADER = ("col", "row", "height_mm", "state", "saturated")
#: Largest truth.csv read, bytes (~30 bytes a column: a million columns is 30 MB).
MAX_FILE_BYTES = 256 * 2**20
STATES = ("valid", "laser_shadow", "camera_occluded", "no_target", "edge")
SEGMENTS = ("normal", "saturated", "shadowed", "edge")
_HIDDEN = ("laser_shadow", "camera_occluded")


def _parse_float(text: str, where: str) -> float:
    text = text.strip()
    if text == "" or text.lower() == "nan":
        return np.nan
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"{where}: {text!r} is not a number") from None


def _check_row_in_image(row: float, image_height: int, where: str) -> None:
    """ValueError naming ``where`` when a finite ``row`` lies outside an image ``image_height`` px tall."""
    if np.isfinite(row) and not -0.5 <= row <= image_height - 0.5:
        raise ValueError(f"{where}: row {row:g} is outside the image (rows 0 to {image_height - 1})")


@dataclasses.dataclass(frozen=True)
class TruthTable:
    """One entry per line crossing.

    Attributes
    ----------
    cols : (N,) int64
        Image column, 0 .. W-1; every column appears at least once.
    rows : (N,) float64
        True subpixel row of the line centre (pixel centres at integers); NaN where unknown.
    height_mm : (N,) float64
        True height above the belt, mm; NaN where unknown.
    state : (N,) str
        One of :data:`STATES`.
    saturated : (N,) bool
        Noise-free peak at or above the ADC full scale.
    """

    cols: np.ndarray
    rows: np.ndarray
    height_mm: np.ndarray
    state: np.ndarray
    saturated: np.ndarray

    def __post_init__(self):
        cols = np.asarray(self.cols)
        if cols.ndim != 1 or cols.size == 0:
            raise ValueError(f"TruthTable.cols must be a non-empty 1-D array, got shape {cols.shape}")
        if not np.issubdtype(cols.dtype, np.integer):
            if not (np.isfinite(cols.astype(np.float64)).all() and (cols == np.round(cols)).all()):
                raise ValueError("TruthTable.cols must hold integer column indices")
        cols = cols.astype(np.int64)
        n = cols.size
        rows = np.asarray(self.rows, dtype=np.float64)
        height = np.asarray(self.height_mm, dtype=np.float64)
        state = np.asarray(self.state, dtype=str)
        saturated = np.asarray(self.saturated)
        for name, arr in (("rows", rows), ("height_mm", height), ("state", state), ("saturated", saturated)):
            if arr.shape != (n,):
                raise ValueError(f"TruthTable.{name} has shape {arr.shape}, expected ({n},) like cols")
        if saturated.dtype != bool:
            if not np.isin(saturated, (0, 1)).all():
                raise ValueError("TruthTable.saturated must hold 0/1 or booleans")
            saturated = saturated.astype(bool)
        if cols.min() < 0:
            raise ValueError(f"TruthTable.cols has a negative column {cols.min()}")
        bad_state = ~np.isin(state, STATES)
        if bad_state.any():
            first = str(state[bad_state][0])
            raise ValueError(f"TruthTable.state has unknown value {first!r}; known: {STATES}")
        # Counted from the distinct columns, not with an arange up to the largest (a column
        # 10**15 would allocate petabytes), and the message names the largest column given.
        given = np.unique(cols)
        largest = int(given[-1])
        if given.size != largest + 1:
            gaps = np.nonzero(np.diff(given) > 1)[0]
            first = 0 if given[0] != 0 else int(given[gaps[0]]) + 1
            raise ValueError(
                f"TruthTable.cols holds {given.size} distinct column(s) but runs to column {largest} "
                f"(first missing: {first}); every column from 0 to the largest needs a line "
                "(no_target if nothing is there)"
            )
        valid = state == "valid"
        if not (np.isfinite(rows[valid]).all() and np.isfinite(height[valid]).all()):
            raise ValueError("TruthTable: every valid crossing needs a finite row and height_mm")
        if np.isfinite(rows[state == "no_target"]).any():
            raise ValueError("TruthTable: no_target lines must have an empty (NaN) row")
        for name, arr in (("cols", cols), ("rows", rows), ("height_mm", height), ("state", state)):
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "saturated", saturated)

    # ---------------------------------------------------------------------------------- building

    @classmethod
    def from_columns(
        cls,
        rows: np.ndarray,
        height_mm: np.ndarray,
        state: np.ndarray | str = "valid",
        saturated: np.ndarray | bool = False,
    ) -> TruthTable:
        """Table with exactly one crossing per column.

        Parameters
        ----------
        rows, height_mm : (W,) float64
            True row (px) and height (mm) of column ``c`` at index ``c``.
        state : (W,) str or str
            Per-column state (broadcast).
        saturated : (W,) bool or bool
            Per-column saturation flag (broadcast).
        """
        rows = np.asarray(rows, dtype=np.float64)
        if rows.ndim != 1:
            raise ValueError(f"TruthTable.from_columns: rows must be 1-D (W,), got shape {rows.shape}")
        w = rows.size
        return cls(
            cols=np.arange(w, dtype=np.int64),
            rows=rows,
            height_mm=np.broadcast_to(np.asarray(height_mm, dtype=np.float64), (w,)).copy(),
            state=np.broadcast_to(np.asarray(state, dtype=str), (w,)).copy(),
            saturated=np.broadcast_to(np.asarray(saturated, dtype=bool), (w,)).copy(),
        )

    # ----------------------------------------------------------------------------------- file I/O

    @classmethod
    def read(cls, path: str | os.PathLike, image_height: int | None = None) -> TruthTable:
        """Read ``truth.csv``; empty or ``nan`` row/height cells become NaN.

        With ``image_height`` (px), a valid crossing whose row lies outside the image
        (``-0.5 .. image_height - 0.5``, pixel centres at integers) is refused, naming its line:
        a row of 1e300 or -5 would otherwise be scored as an error of that size.
        """
        from bench import fileio

        path = Path(path)
        text = fileio.read_text_bounded(path, MAX_FILE_BYTES, "truth table")
        with io.StringIO(text, newline="") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            if header is None or tuple(h.strip() for h in header) != HEADER:
                raise ValueError(f"{path}: header must be exactly {','.join(HEADER)}, got {header}")
            cols, rows, height, state, sat = [], [], [], [], []
            for lineno, rec in enumerate(reader, start=2):
                if not rec:
                    continue
                where = f"{path}:{lineno}"
                if len(rec) != len(HEADER):
                    raise ValueError(f"{where}: expected {len(HEADER)} cells, got {len(rec)}")
                try:
                    cols.append(int(rec[0]))
                except ValueError:
                    raise ValueError(f"{where}: col {rec[0]!r} is not an integer") from None
                rows.append(_parse_float(rec[1], where))
                height.append(_parse_float(rec[2], where))
                state.append(rec[3].strip())
                if image_height is not None and state[-1] == "valid":
                    _check_row_in_image(rows[-1], image_height, where)
                if rec[4].strip() not in ("0", "1"):
                    raise ValueError(f"{where}: saturated must be 0 or 1, got {rec[4]!r}")
                sat.append(rec[4].strip() == "1")
        if not cols:
            raise ValueError(f"{path}: no crossings")
        return cls(
            cols=np.asarray(cols, dtype=np.int64),
            rows=np.asarray(rows, dtype=np.float64),
            height_mm=np.asarray(height, dtype=np.float64),
            state=np.asarray(state, dtype=str),
            saturated=np.asarray(sat, dtype=bool),
        )

    def write(self, path: str | os.PathLike) -> Path:
        """Write ``truth.csv`` atomically, sorted by column (stable); NaN cells are empty."""
        order = np.argsort(self.cols, kind="stable")
        columns = (self.cols, self.rows, self.height_mm, self.state, self.saturated.astype(np.int64))
        return write_csv_columns(path, {name: col[order] for name, col in zip(HEADER, columns, strict=True)})

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The table as ``{header name: (K,) array}`` in :meth:`write`'s order (by column, stable):
        int64 ``col``, float64 ``row`` and ``height_mm``, str ``state``, bool ``saturated``; for
        binary storage (the render cache), read back by :meth:`from_arrays`."""
        order = np.argsort(self.cols, kind="stable")
        return {
            "col": np.asarray(self.cols, dtype=np.int64)[order],
            "row": np.asarray(self.rows, dtype=np.float64)[order],
            "height_mm": np.asarray(self.height_mm, dtype=np.float64)[order],
            "state": np.asarray(self.state, dtype=str)[order],
            "saturated": np.asarray(self.saturated, dtype=bool)[order],
        }

    @classmethod
    def from_arrays(cls, arrays) -> TruthTable:
        """The table :meth:`to_arrays` gave (ValueError when a column is missing or of another
        kind or length)."""
        kinds = {"col": "i", "row": "f", "height_mm": "f", "state": "U", "saturated": "b"}
        columns = {}
        for name, kind in kinds.items():
            a = np.asarray(arrays[name])
            if a.ndim != 1 or a.dtype.kind != kind:
                raise ValueError(f"truth column {name} is {a.dtype}{a.shape}, expected 1-D of kind {kind!r}")
            columns[name] = a
        if len({a.size for a in columns.values()}) != 1 or not columns["col"].size:
            raise ValueError("truth columns are empty or differ in length")
        return cls(
            cols=columns["col"],
            rows=columns["row"],
            height_mm=columns["height_mm"],
            state=columns["state"],
            saturated=columns["saturated"],
        )

    # ------------------------------------------------------------------------------ column views

    @property
    def width(self) -> int:
        """Number of image columns W."""
        return int(self.cols.max()) + 1

    def _any_per_column(self, mask: np.ndarray) -> np.ndarray:
        out = np.zeros(self.width, dtype=bool)
        out[self.cols[mask]] = True
        return out

    def segment_masks(self) -> dict[str, np.ndarray]:
        """Per-column segment membership.

        Returns
        -------
        dict of str -> (W,) bool
            Keys ``normal``, ``saturated``, ``shadowed``, ``edge``; disjoint; columns with only
            ``no_target`` lines are in none.
        """
        valid = self.state == "valid"
        has_edge = self._any_per_column(self.state == "edge")
        has_valid = self._any_per_column(valid) & ~has_edge
        has_saturated = self._any_per_column(valid & self.saturated) & ~has_edge
        has_hidden = self._any_per_column(np.isin(self.state, _HIDDEN))
        return {
            "normal": has_valid & ~has_saturated,
            "saturated": has_saturated,
            "shadowed": ~has_valid & has_hidden & ~has_edge,
            "edge": has_edge,
        }

    def column_segments(self) -> np.ndarray:
        """(W,) str: ``normal``, ``saturated``, ``shadowed`` or ``""`` (no segment)."""
        out = np.full(self.width, "", dtype="<U9")  # longest name: "saturated"
        for name, mask in self.segment_masks().items():
            out[mask] = name
        return out

    def valid_crossings(self, states: tuple[str, ...] = ("valid",)) -> tuple[np.ndarray, np.ndarray]:
        """Valid crossings (or those of ``states`` with a finite row) laid out per column.

        Returns
        -------
        rows : (W, K) float64
            True rows of the valid crossings of each column, NaN-padded; K >= 1 is the largest
            number of valid crossings in one column.
        height_mm : (W, K) float64
            Matching true heights, NaN-padded.
        """
        valid = np.isin(self.state, states) & np.isfinite(self.rows)
        cols = self.cols[valid]
        order = np.lexsort((self.rows[valid], cols))
        cols = cols[order]
        counts = np.bincount(cols, minlength=self.width)
        k = max(int(counts.max(initial=0)), 1)
        # Slot of each crossing within its column: running index since the column's first entry.
        starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
        slot = np.arange(cols.size) - starts[cols]
        rows = np.full((self.width, k), np.nan)
        height = np.full((self.width, k), np.nan)
        rows[cols, slot] = self.rows[valid][order]
        height[cols, slot] = self.height_mm[valid][order]
        return rows, height
