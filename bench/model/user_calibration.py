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


#: Largest calibration file read, bytes (a per-column polynomial for a 16k-wide camera is ~2 MB).
MAX_FILE_BYTES = 16 * 2**20
#: Most polynomial terms (degree + 1): a fitted row -> height polynomial has a handful; more
#: terms than this overflow ``row**k`` for rows of a large sensor.
MAX_POLY_TERMS = 12
#: Largest polynomial coefficient magnitude (mm / px^k); beyond it heights overflow to inf.
MAX_POLY_COEFFICIENT = 1e12
#: Smallest reciprocal condition number of an accepted homography: below it the matrix is
#: singular to float64 precision (it maps the whole image onto a line or a point).
MIN_RCOND = 1e-12


def _homography(values, path: Path) -> Calibration:
    try:
        cal = Calibration(np.asarray(values, dtype=np.float64))
    except (ValueError, TypeError) as exc:
        raise CalibrationFileError(f"{path}: {exc}") from None
    H = cal.H
    if not np.any(H[2]):
        raise CalibrationFileError(f"{path}: the homography's last row is 0 0 0 (w = 0 everywhere)")
    scaled = H / np.abs(H).max()
    rcond = 1.0 / np.linalg.cond(scaled) if np.isfinite(np.linalg.cond(scaled)) else 0.0
    if rcond < MIN_RCOND:
        raise CalibrationFileError(
            f"{path}: the homography is singular (reciprocal condition number {rcond:.2g}); "
            "it maps the image onto a line, not onto the laser plane"
        )
    return cal


def _polynomial(data: dict, path: Path) -> PolynomialCalibration:
    coefficients = data["coefficients"]
    array = np.asarray(coefficients, dtype=np.float64)  # ValueError for ragged or non-numbers
    terms = array.shape[-1] if array.ndim else 0
    if array.ndim not in (1, 2) or terms == 0:
        raise ValueError(
            f"'coefficients' must be a list of numbers or one list per column, got shape {array.shape}"
        )
    if terms > MAX_POLY_TERMS:
        raise ValueError(
            f"{terms} coefficients per column, more than the {MAX_POLY_TERMS} a row polynomial may have"
        )
    if not np.isfinite(array).all() or np.abs(array).max() > MAX_POLY_COEFFICIENT:
        worst = array.ravel()[np.argmax(np.where(np.isfinite(array), np.abs(array), np.inf).ravel())]
        raise ValueError(
            f"coefficient {float(worst)!r} is not a finite number of magnitude <= {MAX_POLY_COEFFICIENT:g}"
        )
    values = {}
    for key, default in (("x0_mm", 0.0), ("mm_per_col", 1.0)):
        values[key] = float(data.get(key, default))
        if not np.isfinite(values[key]) or abs(values[key]) > MAX_POLY_COEFFICIENT:
            raise ValueError(f"'{key}' must be a finite number of magnitude <= {MAX_POLY_COEFFICIENT:g}")
    return PolynomialCalibration(H=np.eye(3), coefficients=array, **values)


def check_width(cal: Calibration, width: int, height: int | None = None, where: str = "calibration") -> None:
    """Check a calibration against the images it will convert (CalibrationFileError, one line).

    A per-column polynomial must hold exactly one list per image column (``width``); with
    ``height``, its heights over rows ``0 .. height - 1`` must be finite, and a homography's
    ``w`` must not reach 0 inside the image (its horizon crossing the frame: heights jump
    through infinity there).
    """
    if isinstance(cal, PolynomialCalibration):
        n = cal.coefficients.shape[0]
        if n != 1 and n != int(width):
            raise CalibrationFileError(
                f"{where}: the polynomial has coefficients for {n} columns; the images are {int(width)} wide"
            )
        if height is not None:
            rows = np.linspace(0.0, float(height) - 1.0, 64)
            with np.errstate(over="ignore", invalid="ignore"):
                heights = cal.height_mm(np.zeros_like(rows) if n == 1 else np.linspace(0, n - 1, 64), rows)
            if not np.isfinite(heights).all():
                raise CalibrationFileError(
                    f"{where}: the polynomial overflows over the image's rows 0..{int(height) - 1}"
                )
        return
    if isinstance(cal, NoCalibration) or height is None:
        return
    H = np.asarray(cal.H)
    corners = np.array([[0, 0], [width - 1, 0], [0, height - 1], [width - 1, height - 1]], dtype=np.float64)
    w = H[2, 0] * corners[:, 0] + H[2, 1] * corners[:, 1] + H[2, 2]
    scale = np.abs(H[2]).sum() * max(width, height)
    if (w.min() <= 0 <= w.max()) or np.abs(w).min() <= 1e-12 * scale:
        raise CalibrationFileError(
            f"{where}: the homography's w = 0 line crosses the {int(width)} x {int(height)} image "
            "(heights go through infinity there)"
        )


def load_calibration(path: str | Path) -> Calibration:
    """Read any accepted calibration file (see the module docstring).

    Raises
    ------
    CalibrationFileError
        Missing, unreadable or malformed file: one line naming it and what was expected.
    """
    from bench import fileio

    path = Path(path)
    try:
        text = fileio.read_text_bounded(path, MAX_FILE_BYTES, "calibration")
    except fileio.InputFileError as exc:
        raise CalibrationFileError(str(exc)) from None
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
                return _polynomial(data, path)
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
