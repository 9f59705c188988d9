"""Calibrations a user brings to ``laserbench extract``: the bench's own or a plain hand-written one.

Accepted files (the format is recognised from the content):

``calibration.json`` as the bench writes it
    ``{"type": "homography", "H": [[...], [...], [...]]}`` (``bench.model.calibration``).
A JSON homography
    ``{"H": [[h00, h01, h02], [h10, h11, h12], [h20, h21, h22]]}``: image (col, row, 1) ->
    laser plane (x_mm, height_mm, 1), up to scale; pixel centres at integers.
A plain-text homography
    Three lines of three numbers (spaces or commas), ``#`` starts a comment; same meaning.
A JSON polynomial ``row -> height`` per column
    ``{"type": "polynomial", "coefficients": [c0, c1, c2, ...]}`` gives
    ``height_mm = c0 + c1 * row + c2 * row**2 + ...`` in every column; ``"coefficients"`` may
    instead hold one list per image column (W lists, column 0 first). Optional ``"x0_mm"`` and
    ``"mm_per_col"`` (default 0 and 1) give ``x_mm = x0_mm + mm_per_col * col`` for range images.

Every calibration answers ``height_mm(cols, rows)`` and ``to_plane(cols, rows)`` with NaN kept NaN.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from bench.errors import UserInputError
from bench.model.calibration import Calibration


class CalibrationFileError(UserInputError):
    """A calibration file that cannot be read (one line naming the file)."""


@dataclasses.dataclass(frozen=True)
class PolynomialCalibration(Calibration):
    """Height as a polynomial in the row, per column (a :class:`Calibration` for the scorer).

    Attributes
    ----------
    coefficients : (W, K) float64 or (1, K)
        ``height_mm = sum_k coefficients[col, k] * row**k``; one row applies to every column.
    x0_mm, mm_per_col : float
        ``x_mm = x0_mm + mm_per_col * col``.
    H : (3, 3)
        Unused (identity); present because the scorer takes a :class:`Calibration`.
    """

    coefficients: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((1, 1)))
    x0_mm: float = 0.0
    mm_per_col: float = 1.0

    def __post_init__(self):
        super().__post_init__()
        c = np.atleast_2d(np.asarray(self.coefficients, dtype=np.float64))
        if c.ndim != 2 or c.shape[1] == 0 or not np.isfinite(c).all():
            raise ValueError(f"polynomial coefficients must be finite, one list per column, got {c.shape}")
        object.__setattr__(self, "coefficients", c)

    def _coefficients_for(self, cols: np.ndarray) -> np.ndarray:
        if self.coefficients.shape[0] == 1:
            return np.broadcast_to(self.coefficients[0], (*cols.shape, self.coefficients.shape[1]))
        idx = np.asarray(cols, dtype=np.float64)
        inside = np.isfinite(idx) & (idx >= 0) & (idx <= self.coefficients.shape[0] - 1)
        out = np.full((*idx.shape, self.coefficients.shape[1]), np.nan)
        out[inside] = self.coefficients[np.rint(idx[inside]).astype(np.intp)]
        return out

    def to_plane(self, cols, rows) -> tuple[np.ndarray, np.ndarray]:
        cols = np.asarray(cols, dtype=np.float64)
        rows = np.asarray(rows, dtype=np.float64)
        cols, rows = np.broadcast_arrays(cols, rows)
        coeffs = self._coefficients_for(cols)
        powers = rows[..., None] ** np.arange(coeffs.shape[-1])
        return self.x0_mm + self.mm_per_col * cols, np.sum(coeffs * powers, axis=-1)

    def to_image(self, x_mm, height_mm):
        raise NotImplementedError("a polynomial calibration maps rows to heights only")

    def to_json(self) -> dict:
        return {
            "type": "polynomial",
            "coefficients": self.coefficients.tolist(),
            "x0_mm": self.x0_mm,
            "mm_per_col": self.mm_per_col,
        }


@dataclasses.dataclass(frozen=True)
class NoCalibration(Calibration):
    """Stands in when no calibration was given: every height is NaN (mm metrics stay empty)."""

    H: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(3))

    def to_plane(self, cols, rows) -> tuple[np.ndarray, np.ndarray]:
        cols, rows = np.broadcast_arrays(
            np.asarray(cols, dtype=np.float64), np.asarray(rows, dtype=np.float64)
        )
        return np.full(cols.shape, np.nan), np.full(rows.shape, np.nan)


def _homography(values, path: Path) -> Calibration:
    try:
        return Calibration(np.asarray(values, dtype=np.float64))
    except (ValueError, TypeError) as exc:
        raise CalibrationFileError(f"{path}: {exc}") from None


def load_calibration(path: str | Path) -> Calibration:
    """Read any accepted calibration file (see the module docstring).

    Raises
    ------
    CalibrationFileError
        Missing, unreadable or malformed file: one line naming it and what was expected.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationFileError(f"calibration {path}: cannot read ({exc})") from None
    expected = (
        'expected a JSON homography {"H": 3x3}, a polynomial {"type": "polynomial", ...} '
        "or 3 lines of 3 numbers"
    )
    try:
        data = json.loads(text)
    except ValueError:
        data = None
    if isinstance(data, dict):
        if data.get("type", "homography") == "homography" and "H" in data:
            return _homography(data["H"], path)
        if data.get("type") == "polynomial":
            try:
                return PolynomialCalibration(
                    H=np.eye(3),
                    coefficients=data["coefficients"],
                    x0_mm=float(data.get("x0_mm", 0.0)),
                    mm_per_col=float(data.get("mm_per_col", 1.0)),
                )
            except (KeyError, ValueError, TypeError) as exc:
                raise CalibrationFileError(f"{path}: bad polynomial calibration ({exc})") from None
        raise CalibrationFileError(f"{path}: unknown calibration JSON; {expected}")
    if data is not None:
        raise CalibrationFileError(f"{path}: {expected}")
    rows = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        line = line.split("#", 1)[0].replace(",", " ").strip()
        if not line:
            continue
        try:
            rows.append([float(v) for v in line.split()])
        except ValueError:
            raise CalibrationFileError(f"{path}:{lineno}: {line!r} is not numbers; {expected}") from None
    if len(rows) != 3 or any(len(r) != 3 for r in rows):
        raise CalibrationFileError(f"{path}: {expected}")
    return _homography(rows, path)
