"""The angle trade-off: coverage against the closed-form occlusion length, sensitivity against the
hand calculation, the predicted sigma_z falling with the angle, the files it writes, one-line
errors. A small sensor and a coarse scan keep the default run to a few seconds."""

from __future__ import annotations

import csv
import math

import pytest
import trimesh

from bench.pipeline.experiments.tradeoff import (
    TRADEOFF_COLUMNS,
    TradeoffError,
    parse_angles,
    run_tradeoff,
)
from tests.helpers.cli import assert_clean_failure, laserbench_inprocess
from tests.helpers.shared import build_once

STANDOFF, RANGE, FOV = 200.0, 40.0, 120.0
#: The slot: a block 80 x 50 x 20 mm with a slot 10 mm wide and 10 mm deep across the scan.
LENGTH, WIDTH, SLOT_WIDTH, SLOT_DEPTH, TOP = 80.0, 50.0, 10.0, 10.0, 20.0
#: 160 x 120 px of 24 um: the sensor of the 640 x 480 x 6 um default, 16x fewer pixels.
SMALL = {"pixel_um": 24.0, "width_px": 160, "height_px": 120}
STEP_MM = 0.5


def _box(x0, x1, y0, y1, z0, z1):
    b = trimesh.creation.box(extents=(x1 - x0, y1 - y0, z1 - z0))
    b.apply_translation(((x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2))
    return b


@pytest.fixture(scope="module")
def slot_stl(tmp_path_factory):
    half, s = LENGTH / 2, SLOT_WIDTH / 2
    part = trimesh.util.concatenate(
        [
            _box(-half, half, -WIDTH / 2, -s, 0, TOP),
            _box(-half, half, s, WIDTH / 2, 0, TOP),
            _box(-half, half, -s, s, 0, TOP - SLOT_DEPTH),
        ]
    )
    path = tmp_path_factory.mktemp("slot") / "slot.stl"
    part.export(path)
    return path


def _sheet(stl):
    return {"part": stl, "units": "mm", "standoff_mm": STANDOFF, "fov_mm": FOV, "range_mm": RANGE, **SMALL}


@pytest.fixture(scope="module")
def run(slot_stl, tmp_path_factory):
    """``(output folder, run_tradeoff's result)``, once per test run (any xdist worker); read only."""

    def build(out):
        return out, run_tradeoff(_sheet(slot_stl), [15, 45], out, step_mm=STEP_MM)

    return build_once(tmp_path_factory, "tradeoff-run", build)


def _hidden_floor_mm(angle_deg: float) -> float:
    """Length of the slot floor the camera cannot see behind the slot's near wall: depth x tan of
    the sight line's angle from vertical. The camera sits ``standoff`` from mid-range (z = range/2)
    at the angle; seen from the floor (z = TOP - depth) its sight line leans by
    atan(standoff sin a / (standoff cos a + range/2 - floor)), a little less than the angle."""
    a = math.radians(angle_deg)
    floor = TOP - SLOT_DEPTH
    return SLOT_DEPTH * STANDOFF * math.sin(a) / (STANDOFF * math.cos(a) + RANGE / 2 - floor)


def test_coverage_matches_the_closed_form_occlusion(run):
    _, result = run
    for row in result["rows"]:
        # The top is the footprint (every (x, y) has part); the camera misses a strip of the
        # floor across the whole length, and the laser (a vertical sheet along x) shadows none.
        expected = 1.0 - _hidden_floor_mm(row["angle_deg"]) / WIDTH
        assert row["coverage"] == pytest.approx(expected, abs=STEP_MM / WIDTH + 0.005), row["angle_deg"]
    # The hand value with tan(angle) itself: the same trend, a little more hidden.
    assert result["rows"][0]["coverage"] > result["rows"][1]["coverage"]
    assert result["rows"][1]["coverage"] > 1.0 - SLOT_DEPTH * math.tan(math.radians(45)) / WIDTH - 0.01


def test_sensitivity_matches_the_hand_calculation(run):
    _, result = run
    # Thin lens focused at the standoff with the fov at mid-range: m = sensor width / fov; a height
    # step dz at mid-range moves the point dz sin(a) across the sight line, m dz sin(a) on the sensor.
    m = SMALL["width_px"] * SMALL["pixel_um"] * 1e-3 / FOV
    for row in result["rows"]:
        hand = m * math.sin(math.radians(row["angle_deg"])) / (SMALL["pixel_um"] * 1e-3)
        # The Scheimpflug tilt stretches the image of the sheet a little (< 1 % at these angles).
        assert row["sensitivity_px_per_mm"] == pytest.approx(hand, rel=0.015)
        assert row["mm_per_px_x"] == pytest.approx(FOV / SMALL["width_px"], rel=1e-6)
        assert row["range_mm"] == pytest.approx(RANGE)


def test_sigma_z_falls_with_the_angle_and_adds_speckle_in_quadrature(run):
    _, result = run
    sigma = [r["sigma_z_mm"] for r in result["rows"]]
    assert sigma[0] > sigma[1] > 0
    for r in result["rows"]:
        assert r["sigma_z_mm"] == pytest.approx(math.hypot(r["sigma_z_noise_mm"], r["sigma_z_speckle_mm"]))
    # The speckle limit goes as 1 / sin(angle) at a fixed aperture.
    s15, s45 = (r["sigma_z_speckle_mm"] for r in result["rows"])
    assert s15 / s45 == pytest.approx(math.sin(math.radians(45)) / math.sin(math.radians(15)), rel=0.02)


def test_files_one_row_per_angle(run):
    out, result = run
    with open(out / "tradeoff.csv", newline="") as f:
        reader = csv.DictReader(f)
        assert tuple(reader.fieldnames) == TRADEOFF_COLUMNS
        rows = list(reader)
    assert [float(r["angle_deg"]) for r in rows] == [15.0, 45.0]
    assert all(r["measured_median_abs_error_mm"] == "" for r in rows)  # nothing rendered
    assert (out / "tradeoff.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "coverage" in (out / "tradeoff.md").read_text()
    for angle in ("angle_15", "angle_45"):
        assert (out / "designs" / angle / "design.json").is_file()
    assert result["failed"] == {}


def test_angles_are_parsed_and_checked():
    assert parse_angles("15, 25,15,45") == [15.0, 25.0, 45.0]
    for bad in ("", "15,x", "0", "90", "nan"):
        with pytest.raises(TradeoffError):
            parse_angles(bad)


def test_render_angles_must_be_among_the_angles(slot_stl, tmp_path):
    with pytest.raises(TradeoffError, match="not among --angles"):
        run_tradeoff(_sheet(slot_stl), [15], tmp_path, render_angles=[30])


def test_cli_needs_units_and_refuses_bad_angles(slot_stl, tmp_path):
    rc, out, err = laserbench_inprocess("experiment", "tradeoff", "--part", slot_stl, "--out", tmp_path)
    assert rc == 2
    assert_clean_failure(rc, out, err, "--units")
    rc, out, err = laserbench_inprocess(
        "experiment", "tradeoff", "--part", slot_stl, "--units", "mm", "--angles", "15,abc", "--out", tmp_path
    )
    assert rc == 2
    assert_clean_failure(rc, out, err, "abc")


@pytest.mark.slow
def test_rendered_angle_gets_measured_errors_on_workers(slot_stl, tmp_path):
    # Two Dask workers, one rendered scan: the measured median |error| sits near the prediction.
    rc, out, err = laserbench_inprocess(
        "experiment", "tradeoff", "--part", slot_stl, "--units", "mm", "--angles", "20,40",
        "--standoff", STANDOFF, "--fov", FOV, "--range", RANGE, "--pixel", 24, "--width", 160,
        "--height", 120, "--step", 1.0, "--render", "40", "--render-frames", 12, "--spp", 2,
        "--workers", 2, "--out", tmp_path,
    )  # fmt: skip
    assert rc == 0, err
    with open(tmp_path / "tradeoff.csv", newline="") as f:
        rows = {float(r["angle_deg"]): r for r in csv.DictReader(f)}
    assert rows[20.0]["measured_median_abs_error_mm"] == ""
    measured = float(rows[40.0]["measured_median_abs_error_mm"])
    assert 0 < measured < 10 * float(rows[40.0]["sigma_z_mm"])
    assert (tmp_path / "scans" / "angle_40" / "range.exr").is_file()
