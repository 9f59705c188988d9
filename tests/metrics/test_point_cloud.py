"""The cloud CSV: written a column at a time, cell for cell what the row writer writes."""

from __future__ import annotations

import numpy as np
import pytest

from bench import fileio
from bench.metrics import point_cloud

POINTS = {
    "x_mm": np.array([1.5, -2.0, 0.1]),
    "y_mm": np.array([0.0, 3.0, -1e-7]),
    "z_mm": np.array([12.7, 0.0, 1e12]),
    "frame": np.array([0, 4, 199]),
    "col": np.array([10, 11, 639]),
    "peak": np.array([200.0, np.nan, np.inf]),
}


def test_csv_cells_are_the_row_writers(tmp_path):
    # float32 coordinates, float column numbers (truncated as int() does), an int extra field
    # (written as a float): the rows of Python scalars the cell-by-cell writer was given.
    mixed = {
        **POINTS,
        "x_mm": POINTS["x_mm"].astype(np.float32),
        "col": np.array([10.0, 11.7, 639.0]),
        "n": np.array([3, -1, 0]),
    }
    rows = [
        [float(np.float32(1.5)), 0.0, 12.7, 0, 10, 200.0, 3.0],
        [float(np.float32(-2.0)), 3.0, 0.0, 4, 11, np.nan, -1.0],
        [float(np.float32(0.1)), -1e-7, 1e12, 199, 639, np.inf, 0.0],
    ]
    text = point_cloud.write_csv(tmp_path / "m.csv", mixed).read_text()
    assert text == fileio.csv_text([*POINTS, "n"], rows)
    assert text.splitlines()[2] == "-2.0,3.0,0.0,4,11,,-1.0"
    assert text.splitlines()[3] == "0.10000000149011612,-1e-07,1000000000000.0,199,639,inf,0.0"


def test_a_frame_number_that_is_no_number_is_refused(tmp_path):
    with pytest.raises(ValueError, match="frame"):
        point_cloud.write_csv(tmp_path / "m.csv", {**POINTS, "frame": np.array([0.0, np.nan, 2.0])})
    assert not (tmp_path / "m.csv").exists()
