"""Scanning under motion: range image, truth, cache resume, skipped work, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bench.metrics.rangeimage import RangeImage, read_heights_exr
from bench.model import sensor
from bench.pipeline.jobs.scan import run_scan, write_scan
from bench.render import radiance as render
from bench.render import scene


@pytest.fixture(scope="module")
def source():
    return scene.resolve("profile_target")


@pytest.fixture(scope="module")
def short_scan(variant, source, tmp_path_factory):
    root = tmp_path_factory.mktemp("cache")
    result = run_scan(source, frames=6, step_mm=10.0, extractor="gaussian", cache_root=root)
    out = tmp_path_factory.mktemp("scan")
    write_scan(result, out, source=source, extractor="gaussian", step_mm=10.0)
    return result, out, root


def test_scan_writes_every_output(short_scan):
    result, out, _ = short_scan
    names = ("range.png", "range.json", "range.exr", "range.tif", "truth_range.exr", "cloud.ply", "cloud.csv")
    names += ("range_native.png", "range_native.json", "range_native.exr", "truth_range_native.exr")
    for name in names + ("scan_scores.json",):
        assert (out / name).is_file(), name
    meta = json.loads((out / "range.json").read_text())
    for key in (
        "resolution_x",
        "resolution_y",
        "resolution_z",
        "offset_x",
        "offset_y",
        "offset_z",
        "frames",
        "step_mm",
    ):
        assert key in meta
    assert meta["grid"] == "rectified" and meta["rule"] == "nearest"
    assert meta["scan"]["step_mm"] == 10.0 and meta["scan"]["direction"] == "+y"
    assert meta["resolution_y"] == 10.0
    native = RangeImage.read_png(out / "range_native.png")
    assert native.raw.dtype == np.uint16 and native.raw.shape == (6, 640)
    native_meta = json.loads((out / "range_native.json").read_text())
    assert native_meta["grid"] == "native" and native_meta["resolution_y"] == -10.0


def test_scan_heights_match_the_target_and_the_truth(short_scan):
    """On the native grid (frame x column), pixel for pixel against the ray-cast truth."""
    result, out, _ = short_scan
    image = RangeImage.read_png(out / "range_native.png")
    truth = read_heights_exr(out / "truth_range_native.exr")
    assert np.nanmax(truth) == pytest.approx(50.0, abs=0.05)
    valid = image.valid
    assert np.percentile(image.heights_mm[valid], 99.9) == pytest.approx(50.0, abs=0.3)
    both = valid & np.isfinite(truth)
    assert np.mean(np.abs(image.heights_mm[both] - truth[both])) < 0.2
    # Holes: the laser shadow behind the prism, in every frame, and nowhere else to speak of.
    holes = ~np.isfinite(truth)
    assert 20 * 6 <= holes.sum() <= 60 * 6
    assert (holes & valid).sum() <= 0.05 * holes.sum()
    assert (~holes & ~valid).sum() <= 0.01 * (~holes).sum()


def test_laser_windows_give_the_lines_the_band_render_gives(short_scan, source, tmp_path, monkeypatch):
    """The windowed frames (laser only where the truth says it can fall, ambient at its own
    spp) against the band render of the same scan: the same truth, the same coverage and the
    same error against it, within Monte Carlo noise (the two use their random numbers differently)."""
    windowed = short_scan[0]
    assert (
        json.loads((short_scan[1] / "scan_scores.json").read_text())["timings"]["render_mode"] == "windowed"
    )
    monkeypatch.setattr(render, "can_render_windowed", lambda *args, **kwargs: False)
    band = run_scan(source, frames=6, step_mm=10.0, extractor="gaussian", cache_root=tmp_path)
    assert band.timings["render_mode"] == "band"
    assert np.array_equal(np.isfinite(band.truth), np.isfinite(windowed.truth))
    _assert_same_errors_within_noise(windowed, band, coverage=0.98, rel=0.15)


def _assert_same_errors_within_noise(a, ref, *, coverage: float, rel: float) -> None:
    """Two scans of the same frames, rendered differently (independent Monte Carlo noise), each
    compared with its truth: ``a`` measures nearly every pixel ``ref`` does, with the same mean
    |error| (within ``rel``) and the same bias (within 4 sigma of the difference of two means)."""
    both = np.isfinite(ref.heights) & np.isfinite(a.heights) & np.isfinite(ref.truth)
    assert both.sum() > coverage * np.isfinite(ref.heights).sum()
    err_ref = ref.heights[both] - ref.truth[both]
    err_a = a.heights[both] - a.truth[both]
    assert np.mean(np.abs(err_a)) == pytest.approx(np.mean(np.abs(err_ref)), rel=rel)
    sigma = np.std(err_ref) * np.sqrt(2.0 / both.sum())
    assert abs(err_a.mean() - err_ref.mean()) < 4 * sigma


def test_object_tops_read_from_the_range_image(short_scan):
    """The prism (50 mm) and the bump (30 mm) as a user reads them off the range image: the
    highest 5 x 5 median, within 0.2 mm; a single pixel's maximum rides on the noise."""
    result, out, _ = short_scan
    objects = json.loads((out / "scan_scores.json").read_text())["objects"]
    assert set(objects) == {"prism", "bump"}
    assert objects["prism"]["top_mm"] == pytest.approx(50.0, abs=0.2)
    assert objects["bump"]["top_mm"] == pytest.approx(30.0, abs=0.2)
    for o in objects.values():
        assert o["error_mm"] == pytest.approx(o["top_mm"] - o["truth_top_mm"])


def test_top_height_ignores_lone_readings_and_invalid_pixels():
    from bench.metrics.range_scores import top_height

    flat = np.full((9, 9), 10.0)
    flat[4, 4] = 99.0  # a lone outlier
    flat[0:3, :] = np.nan  # a hole
    region = np.ones_like(flat, dtype=bool)
    assert top_height(flat, region) == 10.0
    assert np.isnan(top_height(np.full((9, 9), np.nan), region))
    assert np.isnan(top_height(flat, np.zeros_like(region)))
    with pytest.raises(ValueError, match="region shape"):
        top_height(flat, region[:3])


def test_invalid_pixels_stay_invalid(short_scan):
    """Raw 0 in the PNG, NaN in the EXR and no point in the cloud where nothing was measured."""
    result, out, _ = short_scan
    image = RangeImage.read_png(out / "range.png")
    exr = read_heights_exr(out / "range.exr")
    assert np.array_equal(~image.valid, np.isnan(exr))
    native = RangeImage.read_png(out / "range_native.png")
    assert np.array_equal(np.isnan(result.heights), ~native.valid)
    head = (out / "cloud.ply").read_bytes()[:400].decode("latin-1")
    count = int(next(line.split()[-1] for line in head.splitlines() if line.startswith("element vertex")))
    assert count == int(native.valid.sum())  # one point per measured pixel


def test_rerun_renders_nothing_and_gives_the_same_range_image(short_scan, source):
    result, _, root = short_scan
    again = run_scan(source, frames=6, step_mm=10.0, extractor="gaussian", cache_root=root)
    assert again.timings["cache_hits"] == 6
    assert again.timings["render_s"] == 0.0
    assert np.array_equal(again.range_image.raw, result.range_image.raw)


def test_corrupt_cached_frame_is_rendered_again(short_scan, source, tmp_path):
    """A damaged entry is never used: it is detected, dropped and rendered afresh."""
    _, _, root = short_scan
    entries = sorted(p for p in root.iterdir() if p.is_dir() and len(p.name) == 64)
    npz = entries[0] / "arrays.npz"
    data = bytearray(npz.read_bytes())
    data[len(data) // 2] ^= 0xFF
    npz.write_bytes(bytes(data))
    again = run_scan(source, frames=6, step_mm=10.0, extractor="gaussian", cache_root=root)
    assert again.timings["cache_hits"] == 5


@pytest.mark.slow  # a full-frame scan beside a band scan (~5 s)
def test_band_render_gives_the_same_lines_as_the_full_frame(variant, source, tmp_path):
    """The band skip changes nothing beyond Monte Carlo noise (same seeds, same extractor)."""
    band = run_scan(source, frames=3, step_mm=20.0, extractor="cog", spp=4, cache_root=tmp_path)
    full = run_scan(source, frames=3, step_mm=20.0, extractor="cog", spp=4, full_frame=True)
    # Both are noisy measurements (independent noise draws): compare each with the truth.
    _assert_same_errors_within_noise(band, full, coverage=0.9, rel=0.2)
    assert np.array_equal(np.isfinite(band.truth), np.isfinite(full.truth))
    assert band.timings["band_rows"][1] - band.timings["band_rows"][0] < 0.3 * 480


def test_band_holds_every_true_line_of_the_scan(variant, source):
    """The band from the laser plane's sections with the visible surfaces, swept over the scan
    travel, contains every frame's true rows with the margin to spare, yet leaves out the belt's
    underside and everything else no laser light can reach."""
    import mitsuba as mi

    from bench.pipeline.jobs.scan import _moving_shapes
    from bench.render import truth

    loaded = scene.load(source)
    params, moving = _moving_shapes(loaded)
    travel = (-120.0, 40.0)
    band = render.laser_band(loaded, sweeps={k.split(".")[0]: travel for k in moving})
    still = render.laser_band(loaded)
    lo, hi = np.inf, -np.inf
    for shift in np.linspace(*travel, 9):
        for name, v0 in moving.items():
            params[name] = mi.Float((v0 + [0.0, shift, 0.0]).astype(np.float32).ravel())
        params.update()
        table = truth.compute_truth(loaded.scene, loaded.camera, loaded.lasers[0])
        rows = table.rows[np.isfinite(table.rows)]
        lo, hi = min(lo, rows.min()), max(hi, rows.max())
    assert band[0] <= lo - 10 and hi + 10 < band[1]
    assert band[0] <= still[0] and still[1] <= band[1]
    # Belt top at row ~360: its 10 mm underside (rows ~367) is not in the band.
    assert band[1] - hi < 10 + 4


@pytest.mark.slow  # two scans with the kernel history on (~4 s)
def test_frames_after_the_first_compile_nothing(variant, source, tmp_path):
    """Moving meshes through traverse and an opaque seed per frame reuse the compiled kernels."""
    import drjit as dr

    run_scan(source, frames=1, step_mm=1.0, extractor="cog", cache_root=tmp_path / "a")
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        dr.kernel_history()  # clear
        run_scan(source, frames=3, step_mm=1.0, extractor="cog", cache_root=tmp_path / "b")
        history = dr.kernel_history()
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)
    launched = [k for k in history if k.get("type", None) is not None or "hash" in k]
    assert launched, "no kernel launches were recorded"
    compiled = [k for k in launched if not k.get("cache_hit", True) and not k.get("cache_disk", False)]
    assert not compiled, f"{len(compiled)} kernels compiled during the scan"


def _laser_rows(loaded, integrator=None, seed=3):
    import mitsuba as mi

    image = np.array(mi.render(loaded.scene, integrator=integrator, spp=16, seed=dr_opaque(seed)))
    return image[..., -2], image[..., -1]


def dr_opaque(seed):
    import drjit as dr
    import mitsuba as mi

    return dr.opaque(mi.UInt32, seed)


def test_bounces_the_profile_target_leaves_out_barely_move_its_median_line(variant, source):
    """max_depth 1 (the scene's declaration) vs 3: the glossy prism's reflections of the line
    (see tests/pipeline/frames/test_interreflection.py) move some columns, the median line by < 0.03 px."""
    import mitsuba as mi

    from extractors import registry

    loaded = scene.load(source)
    deep = mi.load_dict({"type": "laser_split", "max_depth": 3})
    settings = render.sensor_settings(loaded)
    cog = registry.load("cog")
    rows = []
    for integrator in (None, deep):
        laser, ambient = _laser_rows(loaded, integrator)
        counts = np.rint(sensor.expected_counts(laser, ambient, settings)).astype(np.uint8)
        rows.append(cog.extract(counts, saturation_level=255).rows)
    ok = np.isfinite(rows[0]) & np.isfinite(rows[1])
    assert np.median(np.abs(rows[0][ok] - rows[1][ok])) < 0.03


def test_scene_without_ambient_light_skips_the_ambient_pass(variant, profile_module):
    import mitsuba as mi

    d = profile_module.scene(spp=4)
    d.pop("ambient")
    sc = mi.load_dict(d)
    image = np.array(mi.render(sc, spp=4, seed=dr_opaque(1)))
    assert image[..., -1].max() == 0.0
    assert image[..., -2].max() > 0.0


def test_pinhole_skip_gives_the_same_lines_as_a_vanishing_aperture(variant, profile_module):
    """f_number 0 traces one ray through the lens centre and draws no aperture sample; a thin
    lens whose aperture is 1/10000 of the focal length draws one per ray. The extracted lines
    agree within Monte Carlo noise (the two paths use their random numbers differently)."""
    import mitsuba as mi

    from extractors import registry

    cog = registry.load("cog")
    rows, needs_aperture = [], []
    for f_number in (0.0, 1e4):
        sc = mi.load_dict(profile_module.scene(f_number=f_number, speckle_contrast=0.0))
        needs_aperture.append(sc.sensors()[0].needs_aperture_sample())
        laser = np.array(mi.render(sc, spp=16, seed=dr_opaque(5)))[..., -2]
        counts = np.rint(laser / laser.max() * 250).astype(np.uint8)
        rows.append(cog.extract(counts, saturation_level=255).rows)
    assert needs_aperture == [False, True]
    ok = np.isfinite(rows[0]) & np.isfinite(rows[1])
    assert ok.sum() > 500
    diff = rows[0][ok] - rows[1][ok]
    assert np.median(np.abs(diff)) < 0.03
    # No bias beyond the noise; identical lines (diff all 0, seen on one machine) also pass.
    assert abs(diff.mean()) <= 4 * diff.std() / np.sqrt(ok.sum())


def test_no_speckle_pass_when_the_contrast_is_zero(monkeypatch):
    """Contrast 0 skips the speckle pattern (an FFT per frame) and reads out exactly what the
    speckle pass would give at a contrast too small to change any value."""
    import dataclasses

    rng = np.random.default_rng(0)
    laser = rng.uniform(0, 4000, (60, 80)) * (rng.uniform(size=(60, 80)) > 0.7)
    settings = dataclasses.replace(
        sensor.SensorSettings(), speckle_contrast=1e-300, f_number=4.0, magnification=0.02
    )
    with_pass = sensor.apply_electrons(laser, 50.0, settings, seed=3)

    def no_pattern(*args, **kwargs):
        raise AssertionError("the speckle pattern was computed at contrast 0")

    monkeypatch.setattr(sensor, "speckle_pattern", no_pattern)
    skipped = sensor.apply_electrons(laser, 50.0, dataclasses.replace(settings, speckle_contrast=0.0), seed=3)
    np.testing.assert_array_equal(skipped, with_pass)


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--frames", "0"], ["--frames"]),
        (["--frames", "-5"], ["--frames"]),
        (["--step", "0"], ["--step"]),
        (["--step", "-1.5"], ["--step"]),
        (["--extractor", "nope"], ["nope", "cog"]),
    ],
)
def test_bad_scan_input(tmp_path, args, words):
    from tests.helpers.cli import assert_clean_failure, laserbench_inprocess

    rc, out, err = laserbench_inprocess("scan", "profile_target", "--out", tmp_path / "o", *args)
    assert_clean_failure(rc, out, err, *words)
    assert not (tmp_path / "o" / "range.png").exists()


def test_cache_key_changes_with_anything_that_changes_pixels(source):
    from bench.pipeline.frames.frame import frame_key

    base = frame_key(source, variant="llvm_ad_mono", spp=16, seed=1, band=True)
    assert frame_key(source, variant="llvm_ad_mono", spp=16, seed=1, band=True) == base
    assert frame_key(source, variant="llvm_ad_mono", spp=32, seed=1, band=True) != base
    assert frame_key(source, variant="llvm_ad_mono", spp=16, seed=2, band=True) != base
    assert frame_key(source, variant="llvm_ad_rgb", spp=16, seed=1, band=True) != base
    assert frame_key(source, variant="llvm_ad_mono", spp=16, seed=1, band=False) != base


SCAN_OUTPUTS = ("range.png", "range.json", "range.exr", "truth_range.exr", "cloud.ply", "scan_scores.json")


@pytest.mark.slow  # a 24-frame scan in a child process, interrupted, then resumed (~8-11 s)
def test_ctrl_c_mid_scan_leaves_no_outputs_and_the_rerun_resumes(tmp_path):
    """SIGINT while frames are being cached: exit 130 with one line, no output file (whole or
    partial) in the output folder, every cache entry complete; the same command again takes the
    cached frames and renders only the rest."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from bench.pipeline.frames import render_cache as cache
    from tests.helpers.cli import assert_clean_failure, laserbench
    from tests.helpers.paths import ROOT

    out, root = tmp_path / "scan", tmp_path / "cache"
    args = ["scan", "profile_target", "--frames", "24", "--step", "1", "--out", out, "--cache", root]
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "bench.cli", *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        env=env,
    )

    def entries():  # published entries (a write in progress lives under a temporary name)
        return [
            p
            for p in root.glob("*")
            if cache._KEY_RE.fullmatch(p.name) and (p / cache.MANIFEST_NAME).is_file()
        ]

    deadline = time.monotonic() + 240
    while len(entries()) < 4 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, "the scan ended before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130
    assert_clean_failure(proc.returncode, "", stderr, "interrupted")
    assert "Traceback" not in stdout
    leftovers = sorted(p.name for p in out.iterdir()) if out.exists() else []
    assert leftovers == [], leftovers  # nothing written, not even a temporary file
    cached = entries()
    assert 4 <= len(cached) < 24
    for entry in cached:
        assert cache.load(entry.name, root=root) is not None  # complete and verified

    rc, _, err = laserbench(*args)
    assert rc == 0, err
    for name in SCAN_OUTPUTS:
        assert (out / name).is_file(), name
    assert json.loads((out / "scan_scores.json").read_text())["timings"]["cache_hits"] >= len(cached)


def test_scene_overrides_are_part_of_every_scan_frame_key(short_scan, source):
    """--set on a scan renders anew (no stale cached frame of the defaults) and is cached itself."""
    result, _, root = short_scan
    dim = run_scan(
        source, frames=2, step_mm=10.0, extractor="gaussian", cache_root=root, params={"laser_power": 0.004}
    )
    assert dim.timings["cache_hits"] == 0  # the short scan's first two frames, at another power
    again = run_scan(
        source, frames=2, step_mm=10.0, extractor="gaussian", cache_root=root, params={"laser_power": 0.004}
    )
    assert again.timings["cache_hits"] == 2
