"""`laserbench extract`: camera images in, profiles / detection / scores / range image out."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from scipy.special import ndtr

from bench import fileio
from bench.model.calibration import Calibration
from bench.model.truthtable import TruthTable
from bench.model.user_calibration import (
    CalibrationFileError,
    NoCalibration,
    PolynomialCalibration,
    load_calibration,
)
from bench.pipeline.jobs import extract as ex
from tests.helpers.cli import assert_clean_failure, laserbench_inprocess

W, H = 160, 96


def line_image(centre: float = 40.0, amplitude: float = 3000.0, dtype=np.uint16, clip=None) -> np.ndarray:
    """(H, W) pixel-integrated Gaussian line (sigma 1.8 px) on 100 counts, rows ``centre + ramp``."""
    rows = centre + 6.0 * np.sin(np.arange(W) / 25.0)
    edges = np.arange(H + 1)[:, None] - 0.5
    prof = ndtr((edges[1:] - rows) / 1.8) - ndtr((edges[:-1] - rows) / 1.8)
    img = 100.0 + amplitude * prof / prof.max(axis=0)
    if clip is not None:
        img = np.minimum(img, clip)
    return np.rint(img).astype(dtype), rows


def truth_for(rows: np.ndarray) -> TruthTable:
    return TruthTable.from_columns(rows, (60.0 - rows) / 0.8)


def rows_of(result, label, name):
    return np.asarray(result.lines[label][name].rows)


def test_png16_and_tiff_give_the_same_rows_and_score(tmp_path):
    img, rows = line_image()
    fileio.write_png(tmp_path / "a.png", img)
    import tifffile

    tifffile.imwrite(tmp_path / "a.tif", img)
    frames = ex.load_images(ex.collect_paths([tmp_path / "a.png", tmp_path / "a.tif"]))
    assert [f.label for f in frames] == ["a.png", "a.tif"] and frames[0].full_scale == 65535
    result = ex.run_extract(frames, ["cog", "gaussian"], truth=truth_for(rows))
    a, b = rows_of(result, "a.png", "cog"), rows_of(result, "a.tif", "cog")
    assert np.array_equal(a, b)
    assert np.nanmean(np.abs(a - rows)) < 0.05
    normal = [r for r in result.scores if r["segment"] == "normal" and r["scene"] == "a.png"]
    assert {r["extractor"] for r in normal} == {"cog", "gaussian"}
    assert all(r["mean_abs_px"] < 0.05 and np.isnan(r["mean_abs_mm"]) for r in normal)  # no calibration
    assert result.agreement[0]["median_abs_drow_px"] < 0.05


def test_twelve_bit_tiff_stack_clips_at_4095_and_is_a_scan(tmp_path):
    import tifffile

    pages = np.stack([line_image(40.0 + k, 6000.0, clip=4095)[0] for k in range(3)])
    tifffile.imwrite(tmp_path / "stack.tif", pages, photometric="minisblack")
    frames = ex.load_images([tmp_path / "stack.tif"], bits=12)
    assert [f.label for f in frames] == ["stack.tif#0", "stack.tif#1", "stack.tif#2"]
    assert all(f.full_scale == 4095 for f in frames)
    cal = Calibration.linear(col0=0.0, mm_per_col=0.5, row0=60.0, px_per_mm=0.8)
    result = ex.run_extract(frames, ["gaussian"], calibration=cal, step_mm=0.25)
    assert all(result.clipped[f.label].sum() == W for f in frames)  # every column clipped
    assert result.range_image is not None and result.range_image.shape == (3, W)
    ex.write_extract(result, tmp_path / "out", calibration=cal, inputs={}, step_mm=0.25)
    meta = json.loads((tmp_path / "out" / "range.json").read_text())
    assert meta["resolution_y"] == 0.25 and meta["frames"] == 3 and meta["extractor"] == "gaussian"
    for name in ("range.png", "range.exr", "cloud.ply", "profiles.csv", "detection.csv", "agreement.csv"):
        assert (tmp_path / "out" / name).is_file()
    raw = fileio.read_png(tmp_path / "out" / "range.png")
    assert raw.dtype == np.uint16 and raw.shape == (3, W)
    # One row lower per frame = 1.25 mm lower (0.8 px/mm).
    heights = result.range_image.heights_mm
    assert np.nanmedian(heights[0] - heights[1]) == pytest.approx(1.25, abs=0.05)


def test_folder_is_read_in_name_order_and_text_files_are_skipped(tmp_path):
    for k in (2, 0, 1):
        fileio.write_png(tmp_path / f"f{k}.png", line_image(30.0 + k)[0])
    (tmp_path / "notes.txt").write_text("not a frame")
    assert [p.name for p in ex.collect_paths([tmp_path])] == ["f0.png", "f1.png", "f2.png"]
    assert [p.name for p in ex.collect_paths([str(tmp_path / "f*.png")])] == ["f0.png", "f1.png", "f2.png"]
    with pytest.raises(ex.ExtractInputError, match="matches no file"):
        ex.collect_paths([str(tmp_path / "g*.png")])


def test_exr_channel_and_npy(tmp_path):
    img, rows = line_image()
    fileio.write_exr(
        tmp_path / "r.exr", {"a_dark": np.zeros_like(img, np.float32), "b_laser": img.astype(np.float32)}
    )
    with pytest.raises(ex.ExtractInputError, match="no channel 'nope'"):
        ex.load_images([tmp_path / "r.exr"], channel="nope")
    (frame,) = ex.load_images([tmp_path / "r.exr"], channel="b_laser")
    assert frame.frame.dtype == np.float32 and frame.full_scale is None
    np.save(tmp_path / "r.npy", img.astype(np.float64))
    (npy,) = ex.load_images([tmp_path / "r.npy"])
    result = ex.run_extract([frame, npy], ["cog"])
    assert np.allclose(rows_of(result, frame.label, "cog"), rows_of(result, "r.npy", "cog"))
    assert result.range_image is None and any("calibration" in n for n in result.notes)


def test_unreadable_file_names_it(tmp_path):
    bad = tmp_path / "bad.png"
    bad.write_text("not an image")
    with pytest.raises(ex.ExtractInputError, match="bad.png"):
        ex.load_images([bad])
    import tifffile

    colour = np.zeros((8, 9, 3), np.uint8)
    colour[..., 0] = 200  # a red line: the channels differ, so one must be chosen
    tifffile.imwrite(tmp_path / "rgb.tif", colour, photometric="rgb")
    with pytest.raises(ex.ExtractInputError, match="rgb.tif.*colour"):
        ex.load_images([tmp_path / "rgb.tif"])


def test_extract_scores_a_rendered_frame_exactly_as_run(tmp_path):
    from bench.pipeline.frames.frame import produce_frame, write_frame
    from bench.pipeline.isolation.runner import ExtractorRunner
    from bench.pipeline.jobs.suite import score_frame
    from bench.render import scene

    frame = produce_frame(scene.resolve("textbook_profile"), seed=3)
    write_frame(frame, tmp_path)
    with ExtractorRunner(["cog", "gaussian"]) as runner:
        run_rows, _ = score_frame(frame, ["cog", "gaussian"], runner, "textbook_profile")
    images = ex.load_images([tmp_path / "frame.png"])
    result = ex.run_extract(
        images,
        ["cog", "gaussian"],
        truth=TruthTable.read(tmp_path / "truth.csv"),
        calibration=load_calibration(tmp_path / "calibration.json"),
    )
    keys = ("mean_abs_px", "bias_px", "rms_px", "valid_rate", "false_detect_rate", "mean_abs_mm", "bias_mm")
    for a, b in zip(run_rows, result.scores, strict=True):
        assert (a["extractor"], a["segment"]) == (b["extractor"], b["segment"])
        for k in keys:
            assert a[k] == b[k] or (np.isnan(a[k]) and np.isnan(b[k])), (a["extractor"], a["segment"], k)


def test_a_crashing_ad_hoc_plugin_does_not_stop_the_others(tmp_path):
    plug = tmp_path / "plug.py"
    plug.write_text("import os\n\ndef boom(image):\n    os.abort()\n")
    fileio.write_png(tmp_path / "a.png", line_image()[0])
    result = ex.run_extract(ex.load_images([tmp_path / "a.png"]), ["cog", f"{plug}:boom"])
    outcome = result.outcomes["a.png"][f"{plug}:boom"]
    assert outcome["status"] == "crashed" and "SIGABRT" in outcome["message"]
    assert result.outcomes["a.png"]["cog"]["status"] == "ok"
    assert result.agreement == []  # only one extractor finished


def test_roi_limits_the_search():
    img, rows = line_image(30.0)
    img[80:86] = 60000  # a brighter stripe lower down
    frame = ex.ImageFrame("a", None, img, 65535.0)
    free = ex.run_extract([frame], ["cog"])
    limited = ex.run_extract([frame], ["cog"], roi=(0, 60))
    assert np.nanmedian(rows_of(free, "a", "cog")) > 70
    assert np.nanmax(np.abs(rows_of(limited, "a", "cog") - rows)) < 0.2
    with pytest.raises(ex.ExtractInputError):
        ex.parse_roi("60:10")


# ------------------------------------------------------------------------------- calibrations


def test_calibration_formats(tmp_path):
    H = [[0.5, 0, -10], [0, -1.25, 75], [0, 0, 1]]
    (tmp_path / "h.json").write_text(json.dumps({"H": H}))
    (tmp_path / "h.txt").write_text("# image -> plane\n0.5 0 -10\n0, -1.25, 75\n0 0 1\n")
    for name in ("h.json", "h.txt"):
        cal = load_calibration(tmp_path / name)
        assert cal.height_mm(10.0, 20.0) == pytest.approx(50.0)
    (tmp_path / "p.json").write_text(json.dumps({"type": "polynomial", "coefficients": [75, -1.25]}))
    poly = load_calibration(tmp_path / "p.json")
    assert isinstance(poly, PolynomialCalibration)
    assert poly.height_mm(np.array([0.0, 5.0]), np.array([20.0, np.nan]))[0] == pytest.approx(50.0)
    assert np.isnan(poly.height_mm(np.array([0.0, 5.0]), np.array([20.0, np.nan]))[1])
    per_col = PolynomialCalibration(H=np.eye(3), coefficients=[[0, 1], [0, 2]])
    assert per_col.height_mm(np.array([0.0, 1.0]), np.array([3.0, 3.0])).tolist() == [3.0, 6.0]
    assert np.isnan(NoCalibration().height_mm(1.0, 2.0))


@pytest.mark.parametrize("text", ["1 2 3\n4 5 6\n", '{"type": "spline"}', "a b c\n1 2 3\n4 5 6\n"])
def test_bad_calibration_is_one_line(tmp_path, text):
    path = tmp_path / "c.txt"
    path.write_text(text)
    with pytest.raises(CalibrationFileError) as info:
        load_calibration(path)
    assert "c.txt" in str(info.value) and "\n" not in str(info.value)


# ------------------------------------------------------------------------------------- the CLI


def test_cli_extract_writes_profiles_with_heights_and_a_report(tmp_path):
    img, rows = line_image()
    fileio.write_png(tmp_path / "a.png", img)
    (tmp_path / "cal.txt").write_text("1 0 0\n0 -1.25 75\n0 0 1\n")
    out = tmp_path / "x"
    rc, stdout, err = laserbench_inprocess(
        "extract",
        tmp_path / "a.png",
        "--extractors",
        "cog,cog[half_width=2]",
        "--calibration",
        tmp_path / "cal.txt",
        "--out",
        out,
    )
    assert rc == 0, err
    with open(out / "profiles.csv") as f:
        recs = list(csv.DictReader(f))
    head = ["image", "col", "extractor", "row", "width", "peak", "valid", "height_mm", "x_mm", "sigma_mm"]
    assert list(recs[0]) == head
    # The line is noise-free on a flat background: no noise measured, so no sigma is claimed.
    summary = json.loads((out / "summary.json").read_text())
    assert summary["sigma_mm"]["written"] and "background" in summary["sigma_mm"]["model"]
    assert all(r["sigma_mm"] == "" for r in recs)
    assert {r["extractor"] for r in recs} == {"cog", "cog[half_width=2]"}
    first = next(r for r in recs if r["extractor"] == "cog" and r["col"] == "0")
    assert float(first["height_mm"]) == pytest.approx(75 - 1.25 * float(first["row"]))
    # x by hand from the homography's first row: x = col (1 mm per column from 0).
    seventh = next(r for r in recs if r["extractor"] == "cog" and r["col"] == "7")
    assert float(seventh["x_mm"]) == pytest.approx(7.0)
    assert (out / "report.html").is_file() and "cog[half_width=2]" in stdout
    assert "data:image/png;base64" in (out / "report.html").read_text()


def test_cli_extract_bad_image_is_one_line(tmp_path):
    bad = tmp_path / "bad.png"
    bad.write_text("not an image")
    rc, out, err = laserbench_inprocess("extract", bad, "--out", tmp_path / "x")
    assert_clean_failure(rc, out, err, "bad.png")
    assert not (tmp_path / "x" / "profiles.csv").exists()


def test_fast_rows_writer_matches_the_generic_csv_writer(tmp_path):
    from bench.metrics.rows import ROW_COLUMNS, line_records, write_rows
    from extractors.base import LineResult

    rows = np.linspace(10, 400, 64)
    rows[::5] = np.nan
    lines = {
        "cog": LineResult(rows, rows * 2, rows / 7, np.zeros(64, bool)),
        "a,b[k=1]": LineResult(rows + 0.1, rows, None, np.zeros(64, bool)),
        "dead": None,
    }
    cal = Calibration.linear(col0=0.0, mm_per_col=0.5, row0=60.0, px_per_mm=0.8)
    write_rows(tmp_path / "fast.csv", lines, cal)
    recs = [r for n, line in lines.items() if line is not None for r in line_records(n, line, cal)]
    fileio.write_csv_rows(tmp_path / "ref.csv", ROW_COLUMNS, recs)
    assert (tmp_path / "fast.csv").read_text() == (tmp_path / "ref.csv").read_text()


def test_a_hanging_ad_hoc_plugin_times_out_and_the_others_land(tmp_path):
    plug = tmp_path / "slow.py"
    plug.write_text("import time\n\ndef stuck(image):\n    time.sleep(60)\n")
    fileio.write_png(tmp_path / "a.png", line_image()[0])
    result = ex.run_extract(
        ex.load_images([tmp_path / "a.png"]), ["gaussian", f"{plug}:stuck"], runner_options={"timeout_s": 1.0}
    )
    stuck = result.outcomes["a.png"][f"{plug}:stuck"]
    assert stuck["status"] == "timeout" and "1 s" in stuck["message"]
    assert result.outcomes["a.png"]["gaussian"]["status"] == "ok"
    assert result.detection[0]["detection_rate"] == 1.0


@pytest.mark.parametrize("name", ["gaussian", "cog"])
def test_sigma_mm_from_the_background_noise_is_honest_on_additive_noise(name):
    """On a line under additive Gaussian noise (the model's own case) the measured height errors
    lie within the predicted 2 sigma on 85-100 % of columns, and the rms error is the predicted
    sigma within a factor 1.6."""
    from bench.metrics.frame_sigma import line_sigma_mm
    from bench.pipeline.isolation.runner import ExtractorRunner

    w, h = 400, 96
    rng = np.random.default_rng(1)
    rows = 40.0 + 6.0 * np.sin(np.arange(w) / 25.0)
    edges = np.arange(h + 1)[:, None] - 0.5
    prof = ndtr((edges[1:] - rows) / 1.8) - ndtr((edges[:-1] - rows) / 1.8)
    img = 200.0 + 300.0 * prof / prof.max(axis=0) + rng.normal(0.0, 10.0, (h, w))
    img = np.rint(img).astype(np.uint16)
    cal = Calibration.linear(col0=0.0, mm_per_col=0.5, row0=60.0, px_per_mm=0.8)
    with ExtractorRunner([name]) as runner:
        line = runner.run(name, img, saturation_level=4095).result
    sigma = line_sigma_mm(img, line, cal, name, 4095.0)
    cols = np.arange(w)
    err = cal.height_mm(cols, line.rows) - cal.height_mm(cols, rows)
    m = np.isfinite(sigma) & np.isfinite(err)
    assert m.mean() > 0.95
    assert 0.85 <= np.mean(np.abs(err[m]) <= 2 * sigma[m]) <= 1.0
    assert 1 / 1.6 < np.sqrt(np.mean(err[m] ** 2)) / np.median(sigma[m]) < 1.6


def test_sigma_mm_is_empty_on_a_clipped_line():
    from bench.metrics.frame_sigma import line_sigma_mm
    from bench.pipeline.isolation.runner import ExtractorRunner

    img, _ = line_image(amplitude=6000.0, clip=4095)
    cal = Calibration.linear(col0=0.0, mm_per_col=0.5, row0=60.0, px_per_mm=0.8)
    with ExtractorRunner(["gaussian"]) as runner:
        line = runner.run("gaussian", img, saturation_level=4095).result
    assert np.isfinite(line.rows).all() and np.isnan(line_sigma_mm(img, line, cal, "gaussian", 4095.0)).all()
