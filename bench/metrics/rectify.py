"""Rectification: calibrated points resampled onto a uniform metric (x, y) grid.

What commercial profilers call "uniform spacing" (LMI) or "rectification" (SICK): a scan's
points (x, y, z in mm, in the scene's world frame with the motion undone) are binned into cells
of a regular grid, ``x = col * resolution_x + offset_x`` and ``y = row * resolution_y +
offset_y`` at the cell centres. Each cell takes its value from the points inside it by one
stated rule; a cell no point falls in is invalid (NaN). Nothing is interpolated, so holes, step
edges and occlusion gaps stay empty.

Rules (:data:`RULES`):

- ``nearest``: the point closest to the cell centre (distances in cell units). The default: a
  cell holds a height some pixel measured, never a blend of the two sides of a step.
- ``mean``: the mean of the points in the cell (less noise where cells hold several points).
- ``highest``: the highest point in the cell (what a "top surface" reading wants).

numpy only.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

RULES = ("nearest", "mean", "highest")
DEFAULT_RULE = "nearest"
#: The most cells a rectified grid may have (a 1e308 mm step or a 1e-9 mm spacing is refused,
#: never allocated): 64 Mcells is 512 MB of float64.
MAX_CELLS = 64 * 2**20


@dataclasses.dataclass(frozen=True)
class Grid:
    """A uniform metric grid: cell (row, col) is centred on (x, y) =
    (col * resolution_x + offset_x, row * resolution_y + offset_y), mm.

    Attributes
    ----------
    offset_x, offset_y : float, mm at the centre of cell (0, 0)
    resolution_x, resolution_y : float, mm per cell (> 0: columns run along +x, rows along +y)
    width, height : int, cells
    """

    offset_x: float
    resolution_x: float
    width: int
    offset_y: float
    resolution_y: float
    height: int

    def __post_init__(self):
        for name in ("offset_x", "resolution_x", "offset_y", "resolution_y"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise ValueError(f"Grid: {name} must be a finite number of mm, got {value!r}")
        for name in ("resolution_x", "resolution_y"):
            if getattr(self, name) <= 0:
                raise ValueError(f"Grid: {name} must be > 0 mm, got {getattr(self, name)!r}")
        for name in ("width", "height"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"Grid: {name} must be >= 1 cell, got {getattr(self, name)!r}")
        if self.width * self.height > MAX_CELLS:
            raise ValueError(
                f"Grid: {self.width} x {self.height} cells exceed the limit of {MAX_CELLS} "
                f"(resolution_x {self.resolution_x:g} mm, resolution_y {self.resolution_y:g} mm)"
            )

    @property
    def x_mm(self) -> np.ndarray:
        """(width,) float64 cell-centre x, mm."""
        return self.offset_x + self.resolution_x * np.arange(self.width)

    @property
    def y_mm(self) -> np.ndarray:
        """(height,) float64 cell-centre y, mm."""
        return self.offset_y + self.resolution_y * np.arange(self.height)

    def cell_of(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(row, col, inside) of points (x, y) mm: the cell each point falls in (int64), and
        whether it falls in the grid at all (bool)."""
        col = np.floor((np.asarray(x, float) - self.offset_x) / self.resolution_x + 0.5)
        row = np.floor((np.asarray(y, float) - self.offset_y) / self.resolution_y + 0.5)
        inside = np.isfinite(col) & np.isfinite(row)
        inside &= (col >= 0) & (col < self.width) & (row >= 0) & (row < self.height)
        return np.where(inside, row, 0).astype(np.int64), np.where(inside, col, 0).astype(np.int64), inside

    def geometry(self) -> dict[str, float]:
        """The ``range.json`` geometry keys of this grid (z keys are the range image's)."""
        return {
            "resolution_x": self.resolution_x,
            "resolution_y": self.resolution_y,
            "offset_x": self.offset_x,
            "offset_y": self.offset_y,
        }


def span_grid(
    x_range: tuple[float, float], y_range: tuple[float, float], resolution_x: float, resolution_y: float
) -> Grid:
    """The grid covering ``x_range`` and ``y_range`` (mm, inclusive) with cells of the given size.

    Cell centres start at the low end of each range, so a scan whose profiles sit ``resolution_y``
    apart puts every profile on a row centre.
    """
    for name, value in (("resolution_x", resolution_x), ("resolution_y", resolution_y)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"span_grid: {name} must be a positive number of mm, got {value!r}")
    (x0, x1), (y0, y1) = sorted(map(float, x_range)), sorted(map(float, y_range))
    for name, value in (("x range", x1 - x0), ("y range", y1 - y0)):
        if not math.isfinite(value):
            raise ValueError(f"span_grid: the {name} must be finite mm, got {value!r}")
    width = int(math.floor((x1 - x0) / resolution_x + 0.5)) + 1
    height = int(math.floor((y1 - y0) / resolution_y + 0.5)) + 1
    if width * height > MAX_CELLS:
        raise ValueError(
            f"span_grid: {width} x {height} cells exceed the limit of {MAX_CELLS} "
            f"(x {x0:g}..{x1:g} mm at {resolution_x:g} mm, y {y0:g}..{y1:g} mm at {resolution_y:g} mm)"
        )
    return Grid(x0, float(resolution_x), width, y0, float(resolution_y), height)


def rectify(
    x: np.ndarray,
    y: np.ndarray,
    z: np.ndarray,
    grid: Grid,
    *,
    rule: str = DEFAULT_RULE,
) -> tuple[np.ndarray, np.ndarray]:
    """Resample points onto ``grid``.

    Parameters
    ----------
    x, y, z : (N,) float, mm
        The points; a point with a non-finite coordinate, or outside the grid, is left out.
    grid : Grid
    rule : {"nearest", "mean", "highest"}
        How a cell's points make its value (module docstring).

    Returns
    -------
    heights : (grid.height, grid.width) float64, mm, NaN where no point fell
    source : (grid.height, grid.width) int64
        For ``nearest`` and ``highest``, the index into the inputs of the point a cell holds; for
        ``mean``, the index of the cell's nearest point (so per-point attributes such as sigma can
        be carried over). -1 where the cell is empty.
    """
    if rule not in RULES:
        raise ValueError(f"rectify: rule must be one of {', '.join(RULES)}, got {rule!r}")
    x, y, z = (np.asarray(a, dtype=np.float64).ravel() for a in (x, y, z))
    if not (x.shape == y.shape == z.shape):
        raise ValueError(f"rectify: x, y, z must have one shape, got {x.shape}, {y.shape}, {z.shape}")
    row, col, inside = grid.cell_of(x, y)
    keep = np.flatnonzero(inside & np.isfinite(z))
    cells = row[keep] * grid.width + col[keep]
    n_cells = grid.width * grid.height
    heights = np.full(n_cells, np.nan)
    source = np.full(n_cells, -1, dtype=np.int64)
    if keep.size:
        # Distance to the cell centre in cell units: the tie-break of `nearest` and `mean`.
        dx = (x[keep] - (grid.offset_x + col[keep] * grid.resolution_x)) / grid.resolution_x
        dy = (y[keep] - (grid.offset_y + row[keep] * grid.resolution_y)) / grid.resolution_y
        rank = -z[keep] if rule == "highest" else np.hypot(dx, dy)
        order = np.lexsort((keep, rank, cells))  # by cell, then by rank; ties by input order
        first = np.ones(order.size, dtype=bool)
        first[1:] = cells[order][1:] != cells[order][:-1]
        chosen = order[first]
        source[cells[chosen]] = keep[chosen]
        if rule == "mean":
            total = np.bincount(cells, weights=z[keep], minlength=n_cells)
            count = np.bincount(cells, minlength=n_cells)
            filled = count > 0
            heights[filled] = total[filled] / count[filled]
        else:
            heights[cells[chosen]] = z[keep[chosen]]
    return heights.reshape(grid.height, grid.width), source.reshape(grid.height, grid.width)


def finest_spacing(x_at_rows: np.ndarray) -> float:
    """The finest mm per pixel along x over a set of image rows.

    Parameters
    ----------
    x_at_rows : (R, W) float, mm
        The plane x of every column at each of R image rows (e.g. the first and last row of the
        measuring range); perspective makes the spacing change with the row.

    Returns
    -------
    float
        The smallest median |dx| between neighbouring columns over the rows, mm (> 0).
    """
    x = np.asarray(x_at_rows, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] < 2:
        raise ValueError(f"finest_spacing: need (rows, >= 2 columns) of x, got shape {x.shape}")
    steps = np.abs(np.diff(x, axis=1))
    per_row = np.array([np.median(s[np.isfinite(s) & (s > 0)]) if np.any(s > 0) else np.nan for s in steps])
    per_row = per_row[np.isfinite(per_row)]
    if per_row.size == 0:
        raise ValueError("finest_spacing: no row has two distinct finite column positions")
    return float(per_row.min())
