"""Rectification onto a uniform metric grid, checked by hand-placed points."""

import numpy as np
import pytest

from bench.metrics.rectify import Grid, finest_spacing, rectify, span_grid


def test_span_grid_puts_the_ends_on_cell_centres():
    g = span_grid((-10.0, 10.0), (5.0, 0.0), 0.5, 1.0)
    assert (g.width, g.height) == (41, 6)
    assert g.x_mm[0] == -10.0 and g.x_mm[-1] == pytest.approx(10.0)
    assert g.y_mm[0] == 0.0 and g.y_mm[-1] == pytest.approx(5.0)


def test_each_rule_on_a_cell_with_two_points_and_an_empty_cell_stays_nan():
    g = Grid(0.0, 1.0, 3, 0.0, 1.0, 1)
    # Cell 0 holds 0.1 (z 5) and -0.4 (z 7); cell 1 nothing; cell 2 holds 2.2 (z 1).
    x, y, z = np.array([0.1, -0.4, 2.2]), np.zeros(3), np.array([5.0, 7.0, 1.0])
    near, src = rectify(x, y, z, g, rule="nearest")
    assert near[0, 0] == 5.0 and np.isnan(near[0, 1]) and near[0, 2] == 1.0
    assert src.tolist() == [[0, -1, 2]]
    assert rectify(x, y, z, g, rule="mean")[0][0, 0] == 6.0
    assert rectify(x, y, z, g, rule="highest")[0][0, 0] == 7.0


def test_points_outside_the_grid_or_not_finite_are_left_out():
    g = Grid(0.0, 1.0, 2, 0.0, 1.0, 2)
    h, _ = rectify([-0.6, 0.0, np.nan, 1.0], [0, 5.0, 0, 1.0], [1.0, 2.0, 3.0, np.nan], g)
    assert np.isnan(h).all()


def test_a_mirrored_marker_lands_where_it_is():
    """Rows run along +y: a point at y = +3 is in row 3 of a grid starting at y = 0."""
    g = Grid(0.0, 1.0, 1, 0.0, 1.0, 5)
    h, _ = rectify([0.0], [3.0], [9.0], g)
    assert np.flatnonzero(np.isfinite(h[:, 0])).tolist() == [3]


def test_absurd_grids_are_refused_before_allocating():
    with pytest.raises(ValueError, match="exceed the limit"):
        span_grid((0.0, 1e6), (0.0, 1e6), 0.01, 0.01)
    with pytest.raises(ValueError, match="finite"):
        span_grid((0.0, 1.0), (0.0, float("inf")), 0.1, 0.1)


def test_finest_spacing_is_the_smallest_median_step():
    rows = np.array([np.arange(10) * 0.371, np.arange(10) * 0.336])
    assert finest_spacing(rows) == pytest.approx(0.336)


def test_cloud_files_round_trip_and_trimesh_reads_the_ply(tmp_path):
    import trimesh

    from bench.metrics import point_cloud

    pts = {
        "x_mm": np.array([1.5, -2.0]),
        "y_mm": np.array([0.0, 3.0]),
        "z_mm": np.array([12.7, 0.0]),
        "frame": np.array([0, 4]),
        "col": np.array([10, 11]),
        "peak": np.array([200.0, np.nan]),
        "sigma_mm": np.array([0.01, 0.02]),
    }
    point_cloud.write_ply(tmp_path / "c.ply", pts)
    back = point_cloud.read_ply(tmp_path / "c.ply")
    assert back["frame"].tolist() == [0, 4] and back["sigma_mm"][1] == pytest.approx(0.02)
    verts = np.asarray(trimesh.load(tmp_path / "c.ply").vertices)
    assert verts == pytest.approx(np.array([[1.5, 0.0, 12.7], [-2.0, 3.0, 0.0]]), abs=1e-5)
    point_cloud.write_csv(tmp_path / "c.csv", pts)
    lines = (tmp_path / "c.csv").read_text().splitlines()
    assert lines[0] == "x_mm,y_mm,z_mm,frame,col,peak,sigma_mm" and lines[2].startswith("-2.0,3.0,0.0,4,11,")
    with pytest.raises(ValueError, match="finite"):
        point_cloud.write_ply(tmp_path / "d.ply", {**pts, "z_mm": np.array([np.inf, 0.0])})


def test_a_weak_column_beside_a_gap_is_a_cut_line_and_a_strong_one_is_not():
    from bench.metrics.partial_lines import cut_at_gap

    rows = np.full((2, 10), 100.0)
    rows[:, 5:7] = np.nan  # a shadow: columns 5 and 6 have no line
    peaks = np.full((2, 10), 170.0)
    peaks[0, 4] = 60.0  # frame 0: the border column is weak (cut by the shadow)
    peaks[1, 4] = 165.0  # frame 1: as strong as its neighbours (whole)
    cut = cut_at_gap(rows, peaks)
    assert cut[0].tolist() == [False] * 4 + [True] + [False] * 5
    assert not cut[1].any()
    peaks[0, 2] = 60.0  # weak but not next to a gap: texture, not a cut
    assert not cut_at_gap(rows, peaks)[0, 2]


def test_a_line_is_cut_when_its_fitted_or_its_recorded_peak_is_weak():
    """A half line whose Gaussian fit extrapolates a full peak is cut by its recorded pixels, and
    one whose fit is weak by the fit: either peak set can tell (``cut_lines``)."""
    from bench.metrics.partial_lines import cut_lines

    rows = np.full((3, 10), 100.0)
    rows[:, 5:7] = np.nan
    fitted, recorded = np.full((3, 10), 170.0), np.full((3, 10), 160.0)
    recorded[0, 4] = 63.0  # frame 0: the fit extrapolated, the sensor recorded half a line
    fitted[1, 4] = 60.0  # frame 1: the fit is weak, the brightest pixel is not
    cut = cut_lines(rows, fitted, recorded)
    assert cut[0, 4] and cut[1, 4] and not cut[2].any()
    assert cut.sum() == 2
