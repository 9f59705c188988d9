"""Tests of bench.metrics.rangeimage: quantisation, accessors, exact file round trips, scan images."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bench.metrics.rangeimage import (
    GEOMETRY_KEYS,
    RAW_MAX,
    SCAN_OFFSET_Z_MM,
    SCAN_RESOLUTION_Z_MM,
    RangeImage,
    read_heights_exr,
    representable,
    scan_range_image,
)

GEOM = {"resolution_x": 1.25, "offset_x": -399.375, "resolution_y": 0.5, "offset_y": 10.0}


def scan_heights(frames: int = 23, cols: int = 31, seed: int = 0) -> np.ndarray:
    """A synthetic scan: a sloped ramp plus noise, with holes."""
    rng = np.random.default_rng(seed)
    y = np.arange(frames)[:, None]
    x = np.arange(cols)[None, :]
    h = 5.0 + 0.3 * x + 0.7 * y + rng.normal(0, 0.05, (frames, cols))
    h[rng.random((frames, cols)) < 0.15] = np.nan
    return h


def make(heights=None, **kw) -> RangeImage:
    args = {**GEOM, "resolution_z": 0.01, **kw}
    return RangeImage.from_heights(scan_heights() if heights is None else heights, **args)


# ------------------------------------------------------------------------------ quantisation


def test_from_heights_quantises_to_nearest_count_and_keeps_holes():
    h = scan_heights()
    ri = make(h)
    assert ri.raw.dtype == np.uint16 and ri.shape == h.shape
    np.testing.assert_array_equal(ri.valid, ~np.isnan(h))
    np.testing.assert_array_equal(ri.raw[np.isnan(h)], 0)
    back = ri.heights_mm
    np.testing.assert_array_equal(np.isnan(back), np.isnan(h))
    ok = ~np.isnan(h)
    assert np.abs(back[ok] - h[ok]).max() <= 0.005 + 1e-9  # half a count
    assert np.abs(back[ok] - h[ok]).max() > 0.001  # it really quantised


def test_auto_offset_maps_lowest_valid_height_to_raw_one():
    h = scan_heights()
    ri = make(h)
    lowest = np.nanmin(h)
    assert ri.raw[ri.valid].min() == 1
    assert ri.offset_z == pytest.approx(lowest - 0.01)
    assert ri.heights_mm[np.where(h == lowest)][0] == pytest.approx(lowest, abs=1e-9)


def test_fixed_offset_and_raw_formula():
    h = np.array([[0.0, 1.0, np.nan], [2.5, np.nan, 0.005]])
    ri = RangeImage.from_heights(h, resolution_z=0.01, offset_z=-1.0, **GEOM)
    np.testing.assert_array_equal(ri.raw, [[100, 200, 0], [350, 0, 100]])  # 0.005 -> 100.5 -> 100 (even)
    np.testing.assert_allclose(ri.heights_mm, ri.raw * 0.01 - 1.0 + np.where(ri.raw == 0, np.nan, 0))


def test_x_and_y_come_from_column_and_frame_index():
    ri = make()
    f, w = ri.shape
    np.testing.assert_allclose(ri.x_mm, np.arange(w) * 1.25 - 399.375)
    np.testing.assert_allclose(ri.y_mm, np.arange(f) * 0.5 + 10.0)
    assert ri.x_mm.shape == (w,) and ri.y_mm.shape == (f,)


def test_raw_is_read_only_and_distinct_from_heights():
    ri = make()
    with pytest.raises(ValueError):
        ri.raw[0, 0] = 7
    assert ri.heights_mm.dtype == np.float64
    assert not np.array_equal(ri.raw.astype(np.float64), np.nan_to_num(ri.heights_mm))


def test_all_invalid_scan():
    ri = make(np.full((3, 4), np.nan))
    assert not ri.valid.any() and ri.offset_z == 0.0
    assert np.isnan(ri.heights_mm).all()


@pytest.mark.parametrize(
    "kwargs, heights, needle",
    [
        ({"resolution_z": 0.001}, np.array([[0.0, 70.0]]), "heights_mm span"),  # 70001 counts
        ({"resolution_z": 0.01, "offset_z": 5.0}, np.array([[1.0]]), "offset_z"),  # below raw 1
        ({"resolution_z": 0.01, "offset_z": 0.0}, np.array([[0.0]]), "outside 1..65535"),  # raw 0
        ({"resolution_z": 0.0}, np.ones((2, 2)), "resolution_z"),
        ({"resolution_z": 0.01}, np.array([[1.0, np.inf]]), "heights_mm has infinite"),
        ({"resolution_z": 0.01}, np.ones(5), "heights_mm must be a non-empty 2-D"),
        ({"resolution_z": 0.01, "offset_z": np.nan}, np.ones((2, 2)), "offset_z"),
    ],
)
def test_from_heights_rejects_bad_input_naming_the_parameter(kwargs, heights, needle):
    with pytest.raises(ValueError, match=needle):
        RangeImage.from_heights(heights, **GEOM, **kwargs)


def test_constructor_validation():
    raw = np.ones((2, 2), dtype=np.uint16)
    with pytest.raises(ValueError, match="resolution_x must be non-zero"):
        RangeImage(raw, resolution_x=0, resolution_y=1, resolution_z=1)
    with pytest.raises(ValueError, match="raw must be uint16"):
        RangeImage(raw.astype(float), resolution_x=1, resolution_y=1, resolution_z=1)
    with pytest.raises(ValueError, match="0..65535"):
        RangeImage(np.array([[70000]]), resolution_x=1, resolution_y=1, resolution_z=1)
    with pytest.raises(ValueError, match="meta must not redefine"):
        RangeImage(raw, resolution_x=1, resolution_y=1, resolution_z=1, meta={"offset_z": 3})


# ---------------------------------------------------------------------------------------- files


def test_png16_round_trip_is_exact(tmp_path):
    ri = make(meta={"extractor": "cog"})
    ri_raw = ri.raw.copy()
    ri_raw[0, 0] = 65535  # full 16-bit range survives
    ri = RangeImage(ri_raw, **ri.geometry(), meta=ri.meta)
    extra = {"frames": ri.shape[0], "step_mm": 0.5, "scene_hash": "63dc26b1531af559"}
    png, side = ri.write_png(tmp_path / "range.png", extra=extra)
    assert side == tmp_path / "range.json"
    document = json.loads(side.read_text())
    assert {k: document[k] for k in GEOMETRY_KEYS} == ri.geometry()
    assert document["extractor"] == "cog" and document["frames"] == ri.shape[0]
    back = RangeImage.read_png(png)
    assert back.raw.dtype == np.uint16
    np.testing.assert_array_equal(back.raw, ri.raw)
    assert back.geometry() == ri.geometry()
    assert back.meta == {"extractor": "cog", **extra}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["range.json", "range.png"]


def test_png_explicit_sidecar_and_errors(tmp_path):
    ri = make()
    ri.write_png(tmp_path / "a.png", tmp_path / "geom.json")
    assert RangeImage.read_png(tmp_path / "a.png", tmp_path / "geom.json") == ri
    with pytest.raises(FileNotFoundError, match="sidecar"):
        RangeImage.read_png(tmp_path / "a.png")
    (tmp_path / "a.json").write_text('{"resolution_x": 1}')
    with pytest.raises(ValueError, match="lacks"):
        RangeImage.read_png(tmp_path / "a.png")
    with pytest.raises(ValueError, match="extra must not redefine"):
        ri.write_png(tmp_path / "b.png", extra={"resolution_z": 2})


def test_exr_round_trip_is_bit_exact(tmp_path):
    ri = make()
    ri.write_exr(tmp_path / "range.exr")
    back = read_heights_exr(tmp_path / "range.exr")
    expected = ri.heights_mm.astype(np.float32)
    assert back.dtype == np.float32
    np.testing.assert_array_equal(np.isnan(back), ~ri.valid)
    np.testing.assert_array_equal(back.view(np.uint32)[ri.valid], expected.view(np.uint32)[ri.valid])


def test_truth_heights_to_exr_is_bit_exact(tmp_path):
    truth = scan_heights(seed=3).astype(np.float32)
    RangeImage.heights_to_exr(tmp_path / "truth_range.exr", truth)
    back = read_heights_exr(tmp_path / "truth_range.exr")
    np.testing.assert_array_equal(back.view(np.uint32), truth.view(np.uint32))  # NaN bits too
    with pytest.raises(ValueError, match="heights must be a non-empty 2-D"):
        RangeImage.heights_to_exr(tmp_path / "x.exr", np.ones(4))


@pytest.mark.parametrize("invalid", ["drop", "nan"])
def test_ply_round_trip(tmp_path, invalid):
    import trimesh

    ri = make()
    ri.write_ply(tmp_path / "cloud.ply", invalid=invalid)
    cloud = trimesh.load(tmp_path / "cloud.ply", process=False)
    v = np.asarray(cloud.vertices)
    f, w = ri.shape
    n_valid = int(ri.valid.sum())
    assert len(v) == (n_valid if invalid == "drop" else f * w)
    expected = ri.points_mm(invalid=invalid).astype(np.float32).astype(np.float64)
    np.testing.assert_array_equal(np.isnan(v), np.isnan(expected))
    np.testing.assert_array_equal(v[~np.isnan(v)], expected[~np.isnan(expected)])
    if invalid == "nan":
        # organised: vertex r * W + c is pixel (r, c)
        r, c = np.argwhere(ri.valid)[5]
        assert v[r * w + c] == pytest.approx([ri.x_mm[c], ri.y_mm[r], ri.heights_mm[r, c]], rel=1e-6)
        assert np.isnan(v[~ri.valid.reshape(-1)]).all()
    with pytest.raises(ValueError, match="invalid must be"):
        ri.write_ply(tmp_path / "x.ply", invalid="zero")


# ------------------------------------------------------------------------- a scan's range image


class LinearPlane:
    """A stand-in calibration: column c, row r lies at plane x = 2 c - 10 + 0.1 r mm."""

    def to_plane(self, col, row):
        return 2.0 * col - 10.0 + 0.1 * row, 0.0


def test_representable_is_the_16_bit_span_of_the_z_axis():
    lo = SCAN_OFFSET_Z_MM + SCAN_RESOLUTION_Z_MM
    hi = SCAN_OFFSET_Z_MM + RAW_MAX * SCAN_RESOLUTION_Z_MM
    h = np.array([lo, hi, lo - 1e-6, hi + 1e-6, np.nan, 0.0])
    assert representable(h).tolist() == [True, True, False, False, False, True]


def test_scan_range_image_invalidates_out_of_range_heights_and_places_the_columns():
    heights = np.array([[0.0, 5.0, np.nan, 2000.0], [-100.0, 1.0, 2.0, 3.0]])
    image, kept, out = scan_range_image(heights, LinearPlane(), step_mm=0.5, row=9.0)
    assert out.tolist() == [[False, False, False, True], [True, False, False, False]]
    assert heights[1, 0] == -100.0 and heights[0, 3] == 2000.0  # the input is untouched
    assert np.array_equal(np.isnan(kept), ~image.valid)
    assert image.heights_mm[0, 1] == 5.0 and not image.valid[0, 3]
    g = image.geometry()
    assert g["resolution_x"] == pytest.approx(2.0) and g["offset_x"] == pytest.approx(-9.1)
    assert g["resolution_y"] == 0.5 and g["offset_y"] == 0.0
    assert g["resolution_z"] == SCAN_RESOLUTION_Z_MM and g["offset_z"] == SCAN_OFFSET_Z_MM


def test_scan_range_image_of_one_column():
    image, _, _ = scan_range_image(np.array([[1.0], [2.0]]), LinearPlane(), step_mm=1.0, row=0.0)
    assert image.shape == (2, 1) and image.geometry()["resolution_x"] == 1.0
