"""Regression tests for the fault campaign's fourteen defects (issue 17), one section each.

Each test reproduces what the campaign did (a hostile plugin, a damaged cache, an odd file name,
a bad value) and checks the promise the bench makes: a scan always completes, an unusable cache
costs speed and not results, user and environment mistakes are one line with exit 2.
"""

from __future__ import annotations

import errno
import json
import logging
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from bench import fileio
from bench.pipeline.frames import cache_folder
from bench.pipeline.frames import render_cache as cache
from bench.pipeline.isolation import result_cache as results_cache
from bench.pipeline.isolation.handle import WorkerHandle
from bench.pipeline.isolation.runner import CallOutcome, ExtractorRunner
from extractors.base import ExtractorInputError, FunctionExtractor, check_image
from tests.helpers.cli import laserbench, laserbench_inprocess
from tests.helpers.paths import ROOT
from tests.hostile_plugins import faults
from tests.hostile_plugins.good import centroid_rows

KEY = "ab" * 32


def one_line_error(rc, out, err, code=2):
    assert rc == code, err
    assert "Traceback" not in out + err and "internal error" not in err, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    return lines[0]


def fake_plugins(folder: Path, entries: dict[str, str], dist: str = "fault-fixture") -> Path:
    """A dist-info on ``folder`` registering ``name = module:attr`` entry points; returns folder."""
    info = folder / f"{dist.replace('-', '_')}-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        "[laserbench.extractors]\n" + "".join(f"{n} = {v}\n" for n, v in entries.items())
    )
    return folder


def plugin_env(folder: Path, cache_root: Path) -> dict:
    return {"PYTHONPATH": os.pathsep.join([str(folder), str(ROOT)]), "LASERBENCH_CACHE": str(cache_root)}


def _frame(height=48, width=64):
    rows = np.arange(height, dtype=np.float64)[:, None]
    image = 10 + 200 * np.exp(-0.5 * ((rows - 20.3) / 2.0) ** 2) * np.ones((1, width))
    return np.rint(image).astype(np.uint8)


def _range_image(heights):
    from bench.metrics.rangeimage import RangeImage

    return RangeImage.from_heights(
        heights,
        resolution_z=1 / 64,
        offset_z=-64.0,
        resolution_x=0.1,
        offset_x=0.0,
        resolution_y=0.5,
        offset_y=0.0,
    )


def make_frame():
    """The textbook frame (analytic, no Mitsuba)."""
    from bench.pipeline.frames.frame import analytic_frame
    from bench.render.scene import resolve

    return analytic_frame(resolve("textbook_profile"))


def _load_fixture(name: str):
    return FunctionExtractor(getattr(faults, name), name)


# ------------------------------------------------------------------ 1. a scan always completes


def test_scan_arguments_are_checked_before_any_work():
    from bench.pipeline.jobs.scan import ScanError, check_scan_args

    for kwargs, word in (
        ({"threshold": math.nan}, "--threshold"),
        ({"threshold": -5.0}, "--threshold"),
        ({"threshold": math.inf}, "--threshold"),
        ({"start_mm": math.nan}, "--start"),
        ({"step_mm": math.nan}, "--step"),
    ):
        with pytest.raises(ScanError, match=word):
            check_scan_args(frames=2, **kwargs)
    check_scan_args(frames=2, threshold=0.0, start_mm=-10.0, step_mm=0.5)


@pytest.mark.parametrize("args", [("--threshold", "nan"), ("--threshold", "-5"), ("--start", "nan")])
def test_scan_bad_value_is_one_line_before_writing(tmp_path, args):
    out = tmp_path / "scan"
    rc, o, e = laserbench_inprocess("scan", "profile_target", "--frames", "2", *args, "--out", out)
    assert args[0] in one_line_error(rc, o, e)
    assert not out.exists()


def test_empty_cloud_is_a_valid_ply(tmp_path):

    image = _range_image(np.full((2, 5), np.nan))
    path = image.write_ply(tmp_path / "cloud.ply")
    header = path.read_bytes().split(b"end_header\n")
    assert b"element vertex 0" in header[0] and header[1] == b""


def test_write_scan_failing_midway_keeps_the_previous_scan(tmp_path, monkeypatch):
    from bench.metrics.rangeimage import RangeImage
    from bench.pipeline.jobs import scan
    from bench.render import scene

    source = scene.resolve("profile_target")
    heights = np.full((3, 4), 5.0)
    image = _range_image(heights)
    result = scan.ScanResult(heights, heights, image, {"objects": {}}, {"total_s": 0.0})
    scan.write_scan(result, tmp_path, source=source, extractor="cog", step_mm=0.5)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert json.loads(before["range.json"])["frames"] == 3

    def broken(self, path, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(RangeImage, "write_ply", broken)
    smaller = scan.ScanResult(
        heights[:1],
        heights[:1],
        _range_image(heights[:1]),
        {"objects": {}},
        {},
    )
    with pytest.raises(OSError):
        scan.write_scan(smaller, tmp_path, source=source, extractor="cog", step_mm=0.5)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before  # nothing mixed, no staging left


@pytest.mark.slow  # two scans (~4.5 s); acceptance/faults checks no-valid-point scans
def test_scan_with_no_valid_point_after_a_scan_completes_and_replaces_it(tmp_path):
    # The first scan also runs with the cache root a file (defect 2): it must still scan.
    out = tmp_path / "scan"
    blocked = tmp_path / "cachefile"
    blocked.write_text("not a folder")
    rc, o, e = laserbench_inprocess(
        "scan", "profile_target", "--frames", "3", "--out", out, env={"LASERBENCH_CACHE": str(blocked)}
    )
    assert rc == 0, e
    assert e.count("not writable") == 1  # warned once, not once per frame
    rc, o, e = laserbench_inprocess(
        "scan",
        "profile_target",
        "--frames",
        "2",
        "--threshold",
        "1e9",
        "--out",
        out,
        env={"LASERBENCH_CACHE": str(tmp_path / "cache")},
    )
    assert rc == 0, e
    assert "Traceback" not in e and "nan" not in e.split("->")[0]
    assert "none (no valid point)" in e
    ranges, scores = (
        json.loads((out / "range.json").read_text()),
        json.loads((out / "scan_scores.json").read_text()),
    )
    assert ranges["frames"] == scores["frames"] == 2
    assert b"element vertex 0" in (out / "cloud.ply").read_bytes()
    assert not [p for p in out.iterdir() if p.name.startswith(".scan-staging")]


@pytest.mark.slow  # two scans in child processes (~4.8 s); acceptance/faults checks them
def test_scan_with_a_nan_extractor_completes_with_an_invalid_range_image(tmp_path):
    plugins = fake_plugins(
        tmp_path / "plugins",
        {
            "fault_nan": "tests.hostile_plugins.nan:extract",
            "fault_shape": "tests.hostile_plugins.wrong_shape:extract",
        },
    )
    env = plugin_env(plugins, tmp_path / "cache")
    for name in ("fault_nan", "fault_shape"):
        out = tmp_path / name
        rc, o, e = laserbench(
            "scan", "profile_target", "--frames", "2", "--extractor", name, "--out", out, env=env
        )
        assert rc == 0, e
        assert (out / "range.png").is_file() and (out / "cloud.ply").is_file()
        assert json.loads((out / "range.json").read_text())["frames"] == 2
    scores = json.loads((tmp_path / "fault_shape" / "scan_scores.json").read_text())
    assert scores["extractor_failures"]["by_status"] == {"invalid_output": 2}
    assert "no profile on 2 invalid_output of 2 frames" in e


# --------------------------------------------------------- 2. an unusable cache costs speed only


def test_unwritable_cache_warns_once_and_stores_nothing(tmp_path, caplog, monkeypatch):
    monkeypatch.setattr(cache_folder, "_warned", set())
    blocked = tmp_path / "file"
    blocked.write_text("x")
    with caplog.at_level(logging.WARNING, logger="laserbench.cache"):
        results_cache.store(blocked, KEY, "ok", np.zeros(3), 1.0)
        results_cache.store(blocked, KEY, "ok", np.zeros(3), 1.0)
        assert results_cache.load(blocked, KEY) is None
        assert cache.load(KEY, root=blocked) is None
    warnings = [r for r in caplog.records if "not writable" in r.getMessage()]
    assert len(warnings) == 1 and str(blocked) in warnings[0].getMessage()
    assert blocked.read_text() == "x"  # the user's file is never removed


def test_run_with_the_cache_root_a_file_still_scores(tmp_path):
    blocked = tmp_path / "cachefile"
    blocked.write_text("x")
    rc, o, e = laserbench_inprocess(
        "run",
        "textbook_profile",
        "--extractors",
        "cog",
        "--out",
        tmp_path / "o",
        "--no-report",
        env={"LASERBENCH_CACHE": str(blocked)},
    )
    assert rc == 0, e
    assert (tmp_path / "o" / "textbook_profile" / "scores.csv").is_file()
    assert e.count("not writable") == 1


# --------------------------------------------------------- 3. damaged results cache recovers


@pytest.mark.parametrize(
    "damage", ["folder", "symlink_loop", "garbage", "results_a_file", "results_a_symlink"]
)
def test_damaged_result_entry_is_discarded_and_rewritten(tmp_path, damage):
    rows = np.arange(4, dtype=np.float64)
    results_cache.store(tmp_path, KEY, "ok", rows, 2.5)
    entry = tmp_path / "results" / f"{KEY}.npz"
    if damage == "folder":
        entry.unlink()
        (entry / "inner").mkdir(parents=True)
    elif damage == "symlink_loop":
        entry.unlink()
        entry.symlink_to(entry.name)
    elif damage == "garbage":
        entry.write_bytes(b"\x00garbage" * 7)
    else:
        import shutil

        shutil.rmtree(tmp_path / "results")
        if damage == "results_a_file":
            (tmp_path / "results").write_text("a file where a folder was")
        else:
            (tmp_path / "results").symlink_to("results")
    assert results_cache.load(tmp_path, KEY) is None
    results_cache.store(tmp_path, KEY, "ok", rows, 2.5)
    status, back, ms = results_cache.load(tmp_path, KEY)
    assert status == "ok" and ms == 2.5 and np.array_equal(back, rows)


@pytest.mark.parametrize("damage", ["file", "symlink_loop"])
def test_render_cache_entry_replaced_is_rewritten(tmp_path, damage):
    frame = make_frame()
    cache.store(KEY, frame, root=tmp_path)
    import shutil

    shutil.rmtree(tmp_path / KEY)
    if damage == "file":
        (tmp_path / KEY).write_text("a file where a folder was")
    else:
        (tmp_path / KEY).symlink_to(KEY)
    assert cache.load(KEY, root=tmp_path) is None
    cache.store(KEY, frame, root=tmp_path)
    assert cache.load(KEY, root=tmp_path) is not None
    assert sorted(p.name for p in tmp_path.iterdir()) == [KEY]  # nothing aside is left


# ------------------------------------------------------------------- 4. a flooding plugin


def test_worker_log_is_read_as_its_tail_only(tmp_path, monkeypatch):
    from bench.pipeline.isolation import handle

    worker = WorkerHandle("flood")
    worker.log_fd = os.open(tmp_path / "log", os.O_RDWR | os.O_CREAT)
    os.write(worker.log_fd, b"x" * 5_000_000 + b"the end\n")
    asked = []
    real = os.pread
    monkeypatch.setattr(handle.os, "pread", lambda fd, n, off: asked.append(n) or real(fd, n, off))
    text = worker.read_log()
    assert asked and max(asked) <= handle.LOG_TAIL_BYTES  # not the 5 MB
    assert text.startswith("...\n") and text.endswith("the end\n") and len(text) <= 20_004
    assert os.fstat(worker.log_fd).st_size == 0  # read output is dropped, the file stays small
    assert worker.read_log() == ""
    os.close(worker.log_fd)


def test_flooding_plugin_is_scored_and_its_log_capped():
    with ExtractorRunner(
        ["flood"], isolate=True, probe=False, loader=_load_fixture, trust=lambda n: False, timeout_s=60
    ) as r:
        outcome = r.run("flood", _frame())
    assert outcome.status == "ok"
    assert len(outcome.log) <= 20_004 and outcome.log.endswith("END\n")


# ------------------------------------------------------------------- 5. names are not paths


def test_safe_filename():
    assert fileio.safe_filename("cog") == "cog"
    assert fileio.safe_filename("fir_peak-2.0") == "fir_peak-2.0"
    for hostile in ("../../escaped", "sl/ash", "..", ".hidden", "a\\b", "", "x" * 300):
        name = fileio.safe_filename(hostile)
        assert "/" not in name and "\\" not in name and not name.startswith(".") and 0 < len(name) <= 90
    assert fileio.safe_filename("a/b") != fileio.safe_filename("a_b")


def test_failing_plugin_logs_stay_inside_out(tmp_path):
    from bench.pipeline.jobs.suite import score_frame

    class Failing:
        def run(self, name, image, **kwargs):
            return CallOutcome("failed", None, 0.001, 0.001, "boom", f"log of {name}")

    log_dir = tmp_path / "a" / "b" / "out" / "scene"
    log_dir.mkdir(parents=True)
    names = ["../../escaped", "sl/ash", ".."]
    rows, outcomes = score_frame(make_frame(), names, Failing(), "scene", log_dir=log_dir)
    assert {o["status"] for o in outcomes.values()} == {"failed"}
    written = sorted(p for p in tmp_path.rglob("*") if p.is_file())
    assert len(written) == 3 and all(p.parent == log_dir for p in written)
    assert sorted(p.read_text() for p in written) == sorted(f"log of {n}" for n in names)


# ------------------------------------------------------------ 6. rows outside the image


def test_rows_outside_the_image_are_invalid_output():
    names = ["huge", "infs", "just_above", "edges"]
    with ExtractorRunner(names, isolate=False, probe=False, loader=_load_fixture, trust=lambda n: False) as r:
        got = {n: r.run(n, _frame()) for n in names}
    for name in ("huge", "infs", "just_above"):
        assert got[name].status == "invalid_output", (name, got[name])
        assert "outside the image" in got[name].message
    assert got["edges"].status == "ok"  # -0.5 and H - 0.5 are the contract's bounds, NaN is "no line"


# --------------------------------------------------------- 7. a forking plugin's children


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except FileNotFoundError:
        return False


def test_forked_children_of_a_plugin_end_with_its_worker(tmp_path, monkeypatch):
    mark = tmp_path / "pids"
    monkeypatch.setenv("LASERBENCH_TEST_MARK", str(mark))
    r = ExtractorRunner(
        ["forky"], isolate=True, probe=False, loader=_load_fixture, trust=lambda n: False, timeout_s=30
    )
    try:
        assert r.run("forky", _frame()).status == "ok"
        child = int(mark.read_text().split()[0])
        assert _alive(child)
    finally:
        r.close()
    deadline = time.monotonic() + 5
    while _alive(child) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(child)


def test_caller_gets_eof_soon_after_a_run_with_a_forking_plugin(tmp_path):
    plugins = fake_plugins(tmp_path / "plugins", {"fault_forky": "tests.hostile_plugins.faults:forky"})
    t0 = time.monotonic()
    rc, o, e = laserbench(
        "run",
        "textbook_profile",
        "--extractors",
        "cog,fault_forky",
        "--out",
        tmp_path / "o",
        "--no-report",
        env=plugin_env(plugins, tmp_path / "cache"),
    )
    assert rc == 0, e
    assert time.monotonic() - t0 < 40  # the children sleep 60 s and would hold stdout/stderr


# --------------------------------------------------------------- 8. editor lock files


def test_dangling_editor_lock_beside_python_scenes(tmp_path):
    from bench.pipeline.frames.frame import analytic_frame, frame_key
    from bench.render import scene

    folder = tmp_path / "scenes"
    folder.mkdir()
    (folder / "textbook_profile.py").write_text((ROOT / "scenes" / "textbook_profile.py").read_text())
    (folder / "user.py").write_text(
        'DEFAULTS = {"spp": 4, "seed": 0}\n\ndef scene(**params):\n    return {}\n'
    )
    os.symlink("user@host.12345:1700000000", folder / ".#user.py")
    os.symlink("user@host.12345:1700000000", folder / ".#textbook_profile.py")
    user = scene.resolve(folder / "user.py")
    analytic = scene.resolve(folder / "textbook_profile.py")
    assert user.kind == "python" and analytic.kind == "analytic"
    assert scene.scene_hash(user) and frame_key(user, variant="llvm_ad_mono")
    assert frame_key(analytic) and analytic_frame(analytic).frame.ndim == 2


# ------------------------------------------------------------- 9. odd names, empty --out


def test_scene_named_dots_xml_is_a_user_error(tmp_path):
    from bench.render import scene

    odd = tmp_path / "x" / "...xml"
    odd.parent.mkdir()
    odd.write_text((ROOT / "scenes" / "profile_target.xml").read_text())
    with pytest.raises(scene.SceneError, match="name before its suffix"):
        scene.resolve(odd)
    base = tmp_path / "n"
    rc, o, e = laserbench_inprocess("run", odd, "--extractors", "cog", "--out", base / "out")
    one_line_error(rc, o, e)
    assert not [p for p in base.rglob("*") if p != base / "out"]


@pytest.mark.parametrize("args", [["--out", ""], ["--out="]])
def test_empty_out_is_a_user_error(tmp_path, args):
    rc, o, e = laserbench_inprocess(
        "run", "textbook_profile", "--extractors", "cog", *args, cwd=tmp_path, env={"PYTHONPATH": str(ROOT)}
    )
    assert "--out" in one_line_error(rc, o, e)
    assert not any(tmp_path.iterdir())
    with pytest.raises(ValueError, match="empty"):
        fileio.writable_dir("")


# ---------------------------------------------------- 10-11. values and mistakes, one line


def test_non_finite_scene_parameters_are_refused():
    from bench.render import scene_checks

    with pytest.raises(ValueError, match="'ambient_radiance' must be a finite number"):
        scene_checks.check_finite_params("s.xml", {"spp": "16", "ambient_radiance": "nan"})
    with pytest.raises(ValueError, match="'power'"):
        scene_checks.check_finite_params("s.xml", {"power": float("inf")})
    scene_checks.check_finite_params(
        "s.xml", {"spp": 16, "filename": "meshes/x.ply", "ambient_radiance": "-1"}
    )


def _xml(tmp_path, old, new):
    text = (ROOT / "scenes" / "profile_target.xml").read_text()
    assert old in text
    path = tmp_path / "scene.xml"
    path.write_text(text.replace(old, new).replace('value="meshes/', f'value="{ROOT}/scenes/meshes/'))
    return path


@pytest.mark.parametrize(
    "old, new, words",
    [
        (
            'name="ambient_radiance" value="6.23e-7"',
            'name="ambient_radiance" value="nan"',
            ["ambient_radiance", "finite"],
        ),
        (
            'name="ambient_radiance" value="6.23e-7"',
            'name="ambient_radiance" value="-1"',
            ["ambient_radiance", "outside 0"],
        ),
        ('<integer name="height" value="480"/>', '<integer name="height" value="1"/>', ["film", "640 x 1"]),
        ('<integer name="height" value="480"/>', '<integer name="height" value="0"/>', ["film", "640 x 0"]),
    ],
)
def test_bad_scene_values_are_scene_errors(tmp_path, mi, old, new, words):
    from bench.render import scene

    source = scene.resolve(_xml(tmp_path, old, new))
    with pytest.raises(scene.SceneError) as info:
        scene.load(source)
    for word in words:
        assert word in str(info.value)


def test_scalar_variant_is_a_backend_error(variant):
    from bench.render.mitsuba_env import BackendError, ensure_variant

    with pytest.raises(BackendError, match="llvm_ad_mono"):
        ensure_variant("scalar_rgb")
    import mitsuba

    assert mitsuba.variant() == variant  # the session's variant is untouched


def test_scene_with_no_line_in_view_warns_and_draws_without_matplotlib_noise(tmp_path):
    # A film two rows high sees no laser line: every score is empty, and the user is told so.
    scene = _xml(tmp_path, '<integer name="height" value="480"/>', '<integer name="height" value="2"/>')
    rc, o, e = laserbench_inprocess(
        "run",
        scene,
        "--extractors",
        "cog",
        "--out",
        tmp_path / "o",
        env={"LASERBENCH_CACHE": str(tmp_path / "c")},
    )
    assert rc == 0, e
    assert "no laser line in view" in e
    assert "Warning" not in e and "warnings.warn" not in e and "legend" not in e


def test_environment_errors_are_one_line():
    from bench.cli.main import environment_error, interrupted

    full = OSError(errno.ENOSPC, "No space left on device", "/o/.frame.png.x.tmp", None, "/o/frame.png")
    assert environment_error(full) == "cannot write /o/frame.png: No space left on device"
    assert "Read-only file system" in environment_error(OSError(errno.EROFS, "Read-only file system", "/o/a"))
    assert environment_error(OSError(errno.ENOENT, "No such file", "/x")) == ""  # a bench bug stays one
    assert environment_error(ValueError("x")) == ""
    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise ImportError("initialization of _mitsuba raised unreported exception") from exc
    except ImportError as wrapped:
        assert interrupted(wrapped)
    assert not interrupted(ValueError("x"))


def test_folder_where_frame_png_goes_is_one_line(tmp_path):
    (tmp_path / "o" / "frame.png").mkdir(parents=True)
    rc, o, e = laserbench_inprocess("render", "textbook_profile", "--out", tmp_path / "o")
    assert "frame.png" in one_line_error(rc, o, e)


def test_calibrate_without_a_target_is_one_line(tmp_path):
    rc, o, e = laserbench_inprocess("calibrate", "profile_target", "--out", tmp_path / "o")
    assert "CALIBRATION_TARGET" in one_line_error(rc, o, e)


def test_ctrl_c_while_mitsuba_loads_exits_130(tmp_path):
    e = dict(os.environ)
    e.pop("CI", None)
    e["LASERBENCH_CACHE"] = str(tmp_path / "cache")
    p = subprocess.Popen(
        [sys.executable, "-m", "bench.cli", "render", "profile_target", "--out", str(tmp_path / "o")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=e,
        cwd=ROOT,
    )
    # Interrupt as soon as Dr.Jit's library is mapped into the process: inside Mitsuba's import or
    # the first kernels (a fixed sleep raced a fast machine that had already finished).
    deadline = time.monotonic() + 60
    while p.poll() is None and time.monotonic() < deadline:
        try:
            if "drjit" in Path(f"/proc/{p.pid}/maps").read_text():
                break
        except OSError:
            pass
        time.sleep(0.005)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "Traceback" not in out + err and "internal error" not in err


# ----------------------------------------------------------------------- 12. mesh files


def test_mesh_files_must_be_regular_and_within_the_cap(tmp_path, monkeypatch):
    from bench.render import scene_checks

    with pytest.raises(ValueError, match="not a regular file"):
        scene_checks.check_mesh_file(Path("/dev/zero"), "s.xml")
    fifo = tmp_path / "fifo.ply"
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match="not a regular file"):
        scene_checks.check_mesh_file(fifo, "s.xml")
    with pytest.raises(ValueError, match="cannot be read"):
        scene_checks.check_mesh_file(tmp_path / "missing.ply", "s.xml")
    big = tmp_path / "big.ply"
    big.write_bytes(b"\0" * (3 * 2**20))
    monkeypatch.setenv(scene_checks.MAX_MESH_ENV, "2")
    with pytest.raises(ValueError, match="more than the 2 MB"):
        scene_checks.check_mesh_file(big, "s.xml")
    monkeypatch.setenv(scene_checks.MAX_MESH_ENV, "4")
    scene_checks.check_mesh_file(big, "s.xml")


def test_dev_zero_mesh_is_refused_quickly(tmp_path, mi):
    import re

    from bench.render import scene

    text = (ROOT / "scenes" / "profile_target.xml").read_text()
    text, n = re.subn(
        r'(<string\s+name="filename"\s+value=")[^"]+\.ply(")', r"\g<1>/dev/zero\2", text, count=1
    )
    assert n == 1
    path = tmp_path / "zero.xml"
    path.write_text(text.replace('value="meshes/', f'value="{ROOT}/scenes/meshes/'))
    t0 = time.perf_counter()
    with pytest.raises(scene.SceneError, match="/dev/zero.*not a regular file"):
        scene.load(scene.resolve(path))
    assert time.perf_counter() - t0 < 10


# ------------------------------------------------------- 13. the whole plugin in the key


def _installed_plugin(site: Path, dist: str, editable: bool = False) -> Path:
    """A plugin package ``<dist>_pkg`` (``__init__`` importing ``impl``) with its dist-info."""
    src = site / "src" if editable else site
    pkg = src / f"{dist}_pkg"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("from .impl import f\n")
    (pkg / "impl.py").write_text("OFFSET = 0.0\n")
    info = site / f"{dist}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1\n")
    if editable:
        (info / "direct_url.json").write_text(
            json.dumps({"url": src.as_uri(), "dir_info": {"editable": True}})
        )
        (info / "RECORD").write_text(f"__editable__.{dist}.pth,,\n{info.name}/METADATA,,\n")
    else:
        (info / "RECORD").write_text(
            f"{dist}_pkg/__init__.py,,\n{dist}_pkg/impl.py,,\n{dist}_pkg/__pycache__/impl.cpython-311.pyc,,\n"
            f"{info.name}/METADATA,,\n{info.name}/RECORD,,\n"
        )
    return pkg / "impl.py"


@pytest.mark.parametrize("editable", [False, True])
def test_distribution_digest_covers_every_module(tmp_path, monkeypatch, editable):
    dist = f"faultplug_{'e' if editable else 'w'}"
    impl = _installed_plugin(tmp_path, dist, editable)
    monkeypatch.syspath_prepend(str(tmp_path))
    before = results_cache.distribution_digest(dist)
    assert before and before == results_cache.distribution_digest(dist)
    (impl.parent / "__pycache__").mkdir(exist_ok=True)
    (impl.parent / "__pycache__" / "impl.cpython-311.pyc").write_bytes(b"compiled")
    assert results_cache.distribution_digest(dist) == before  # compiled files do not count
    impl.write_text("OFFSET = 5.0\n")
    assert results_cache.distribution_digest(dist) != before
    assert results_cache.distribution_digest("no-such-dist-anywhere") is None


def test_result_key_of_a_plugin_follows_its_other_modules(tmp_path, monkeypatch):
    from extractors import registry

    impl = _installed_plugin(tmp_path, "faultplug_k")
    monkeypatch.syspath_prepend(str(tmp_path))
    info = registry.EntryPointInfo("memo_x", "faultplug_k_pkg:f", "faultplug_k", False)
    monkeypatch.setattr(registry, "available", lambda: {"memo_x": info})
    before = results_cache.result_key(KEY, "memo_x")
    impl.write_text("OFFSET = 5.0\n")
    assert before and results_cache.result_key(KEY, "memo_x") != before


# ------------------------------------------------------------------------- 14. smaller


def test_abandoned_temporaries_are_swept_at_the_next_start(tmp_path, monkeypatch):
    monkeypatch.setattr(cache_folder, "_swept", set())
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    host = cache.writer_tag().rsplit(".", 1)[0]
    abandoned = tmp_path / f"{KEY}.tmp-{host}.{dead.pid}-abc123"
    running = tmp_path / f"{KEY}.tmp-{host}.{os.getppid()}-def456"
    (tmp_path / "results").mkdir()
    abandoned_result = tmp_path / "results" / f".{KEY}.tmp-{host}.{dead.pid}-ghi789.npz"
    for folder in (abandoned, running):
        folder.mkdir()
        (folder / "arrays.npz").write_bytes(b"partial")
    abandoned_result.write_bytes(b"partial")
    cache.store("cd" * 32, make_frame(), root=tmp_path)
    assert not abandoned.exists() and not abandoned_result.exists()
    assert running.exists()  # its writer still runs


def test_report_markdown_escapes_html_in_names():
    from bench.reporting.document import Document, render_markdown

    doc = Document()
    doc.heading(2, "<script>alert(1)</script>")
    doc.text("extractor <img src=x onerror=alert(1)> & co")
    text = render_markdown(doc, "t", "figures")
    assert "<script>" not in text and "<img" not in text
    assert "&lt;script" in text and "&amp; co" in text  # a lone ">" opens nothing (bench.markdown)


@pytest.mark.slow  # three `run`s with the report drawn (~7 s); acceptance/faults checks it too
def test_emptied_report_is_redrawn(tmp_path):
    out = tmp_path / "o"
    env = {"LASERBENCH_CACHE": str(tmp_path / "c")}
    rc, o, e = laserbench_inprocess("run", "textbook_profile", "--extractors", "cog", "--out", out, env=env)
    assert rc == 0, e
    drawn = (out / "report.html").read_bytes()
    rc, o, e = laserbench_inprocess("run", "textbook_profile", "--extractors", "cog", "--out", out, env=env)
    assert "inputs unchanged" in e
    (out / "report.html").write_bytes(b"")
    rc, o, e = laserbench_inprocess("run", "textbook_profile", "--extractors", "cog", "--out", out, env=env)
    assert rc == 0 and "inputs unchanged" not in e
    assert (out / "report.html").read_bytes() == drawn
    assert "Warning" not in e


def test_float16_image_is_the_documented_input_error():
    from extractors import registry

    image = _frame().astype(np.float16)
    with pytest.raises(ExtractorInputError, match="float16"):
        check_image(image)
    with pytest.raises(ExtractorInputError):
        registry.load("gaussian").extract(image)


def test_in_process_extractor_cannot_turn_the_frame_writable():
    frame = _frame()
    original = frame.copy()
    names = ["scribbler", "good"]
    loader = {"scribbler": _load_fixture("scribbler"), "good": FunctionExtractor(centroid_rows, "good")}
    with ExtractorRunner(
        names, isolate=False, probe=False, loader=loader.__getitem__, trust=lambda n: True
    ) as r:
        scribbled = r.run("scribbler", frame)
        good = r.run("good", frame)
    assert scribbled.status == "failed" and "WRITEABLE" in scribbled.message
    assert np.array_equal(frame, original)
    assert good.ok and np.allclose(good.result.rows, centroid_rows(original), equal_nan=True)


def test_a_backend_probe_started_ahead_is_the_one_collected(monkeypatch):
    """``start_probe`` starts the child ahead of need; ``probe_backend`` collects that child's
    answer (no second child) and a failing child is reported with its last error line."""
    from bench.render import mitsuba_env

    monkeypatch.delenv(mitsuba_env.ENV_VAR, raising=False)
    monkeypatch.setattr(mitsuba_env, "_started", {})
    monkeypatch.setattr(mitsuba_env, "_answers", {})
    monkeypatch.setattr(mitsuba_env, "_PROBE", "import sys; sys.exit('the backend is broken')")
    real_exists = mitsuba_env.os.path.exists
    monkeypatch.setattr(mitsuba_env.os.path, "exists", lambda p: p != "/dev/nvidiactl" and real_exists(p))
    monkeypatch.setattr("shutil.which", lambda name: None)
    mitsuba_env.start_probe()
    started = mitsuba_env._started["llvm"]
    spawned = []
    monkeypatch.setattr(mitsuba_env, "_probe_process", lambda backend: spawned.append(backend))
    ok, tail = mitsuba_env.probe_backend("llvm")
    assert (ok, tail) == (False, "the backend is broken")
    assert started.returncode == 1 and not spawned and not mitsuba_env._started
    assert mitsuba_env.probe_backend("llvm") == (ok, tail) and not spawned  # answered once
    mitsuba_env.start_probe()  # the answer is known: nothing to start
    assert not mitsuba_env._started
