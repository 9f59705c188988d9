"""Tests of bench.pipeline.frames.render_cache: keys, exact round trip, corruption, concurrency, warm path."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from bench.pipeline.frames import render_cache as cache
from bench.pipeline.frames.frame import Frame, analytic_frame
from bench.render.scene import resolve
from tests.helpers.paths import ROOT

KEY = cache.cache_key("63dc26b1531af559", {"spp": 64, "variant": "scalar_rgb"}, {"numpy": "2.4"}, 0)


@pytest.fixture(scope="module")
def frame() -> Frame:
    """The textbook frame (no Mitsuba), with meta values JSON alone would not round-trip."""
    f = analytic_frame(resolve("textbook_profile"))
    meta = dict(f.meta, odd={"tuple": (1, 2.5, "a"), "nan": float("nan"), "inf": -np.inf})
    meta["looks_like_a_tag"] = {"__tuple__": [1, 2]}
    return dataclasses.replace(f, meta=meta)


def assert_same_frame(a: Frame, b: Frame) -> None:
    for name in ("frame", "laser", "ambient"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        assert x.tobytes() == y.tobytes(), name  # bit-exact
    for name in ("cols", "rows", "height_mm", "state", "saturated"):
        np.testing.assert_array_equal(getattr(a.truth, name), getattr(b.truth, name), err_msg=name)
    np.testing.assert_array_equal(a.calibration.H, b.calibration.H)
    assert a.settings == b.settings
    assert json.dumps(a.meta, sort_keys=True, default=repr) == json.dumps(
        b.meta, sort_keys=True, default=repr
    )
    assert repr(a.meta) == repr(b.meta)  # tuples stay tuples, NaN stays NaN


def entries(root: Path) -> list[str]:
    return sorted(p.name for p in root.iterdir())


# ------------------------------------------------------------------------------------- key / dir


def test_cache_key_is_canonical_and_sensitive():
    base = ("abc", {"spp": 64, "band": [10, 20]}, {"mitsuba": "3.9.1"}, 0)
    k = cache.cache_key(*base)
    assert len(k) == 64 and int(k, 16) >= 0
    assert cache.cache_key("abc", {"band": (10, 20), "spp": np.int64(64)}, {"mitsuba": "3.9.1"}, 0) == k
    assert cache.cache_key("abd", *base[1:]) != k
    assert cache.cache_key("abc", {"spp": 65, "band": [10, 20]}, *base[2:]) != k
    assert cache.cache_key("abc", base[1], {"mitsuba": "3.9.2"}, 0) != k
    assert cache.cache_key(*base[:3], 1) != k
    assert cache.cache_key(*base[:3], None) != k
    with pytest.raises(ValueError, match=r"params\['spp'\] is nan"):
        cache.cache_key("abc", {"spp": float("nan")}, {}, 0)
    with pytest.raises(ValueError, match="scene_hash"):
        cache.cache_key("", {}, {}, 0)
    with pytest.raises(ValueError, match="seed"):
        cache.cache_key("abc", {}, {}, 1.5)


def test_cache_dir_precedence(monkeypatch, tmp_path):
    monkeypatch.setenv("LASERBENCH_CACHE", str(tmp_path / "env"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache.cache_dir(tmp_path / "cli") == tmp_path / "cli"
    assert cache.cache_dir() == tmp_path / "env"
    monkeypatch.delenv("LASERBENCH_CACHE")
    assert cache.cache_dir() == tmp_path / "xdg" / "laserbench"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/ignored")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache.cache_dir() == tmp_path / "home" / ".cache" / "laserbench"


def test_keys_are_checked(tmp_path):
    with pytest.raises(ValueError, match="64 lowercase hex"):
        cache.load("../etc", root=tmp_path)
    with pytest.raises(ValueError, match="64 lowercase hex"):
        cache.entry_path(KEY.upper(), tmp_path)


# ------------------------------------------------------------------------------------ round trip


def test_miss_then_store_then_exact_hit(tmp_path, frame):
    assert cache.load(KEY, root=tmp_path) is None
    path = cache.store(KEY, frame, root=tmp_path)
    assert path == tmp_path / KEY and entries(tmp_path) == [KEY]
    assert sorted(p.name for p in path.iterdir()) == ["arrays.npz", "manifest.json"]
    back = cache.load(KEY, root=tmp_path)
    assert back is not None
    assert_same_frame(frame, back)
    assert back.meta["odd"]["tuple"] == (1, 2.5, "a") and np.isnan(back.meta["odd"]["nan"])
    assert back.meta["looks_like_a_tag"] == {"__tuple__": [1, 2]}


def test_uint16_frame_round_trip(tmp_path, frame):
    f16 = dataclasses.replace(frame, frame=(frame.frame.astype(np.uint16) * 257))
    cache.store(KEY, f16, root=tmp_path)
    assert_same_frame(f16, cache.load(KEY, root=tmp_path))


def test_numpy_scalars_in_meta_come_back_as_python_numbers(tmp_path, frame):
    f = dataclasses.replace(frame, meta={"n": np.int64(3), "x": np.float32(0.1), "b": np.bool_(True)})
    cache.store(KEY, f, root=tmp_path)
    meta = cache.load(KEY, root=tmp_path).meta
    assert meta == {"n": 3, "x": float(np.float32(0.1)), "b": True}
    assert [type(v) for v in meta.values()] == [int, float, bool]


def test_store_rejects_unserialisable_meta(tmp_path, frame):
    bad = dataclasses.replace(frame, meta={"path": object()})
    with pytest.raises(ValueError, match=r"frame.meta\['path'\] holds a object"):
        cache.store(KEY, bad, root=tmp_path)
    assert entries(tmp_path) == []  # nothing half-written left behind


# ------------------------------------------------------------------------------------ corruption


def _flip_byte(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _change_a_truth_row(path: Path) -> None:
    """A plausible edit: one truth row moved by 0.01 px, the npz rewritten whole (still a valid
    archive and truth table: only the checksum can tell)."""
    with np.load(path) as archive:
        arrays = {n: archive[n] for n in archive.files}
    arrays["truth_row"][100] += 0.01
    np.savez(path, **arrays)
    if path.suffix != ".npz":  # np.savez appends .npz to a name without it
        Path(str(path) + ".npz").replace(path)


def _edit_meta_value(path: Path) -> None:
    document = json.loads(path.read_text())
    document["body"]["meta"]["seed"] = 12345  # valid JSON, plausible, wrong
    path.write_text(json.dumps(document))


CORRUPTIONS = {
    "npz byte flipped": ("arrays.npz", _flip_byte),
    "npz truncated": ("arrays.npz", _truncate),
    "npz deleted": ("arrays.npz", Path.unlink),
    "truth row changed": ("arrays.npz", _change_a_truth_row),
    "manifest deleted": ("manifest.json", Path.unlink),
    "manifest garbage": ("manifest.json", lambda p: p.write_text("{not json")),
    "manifest truncated": ("manifest.json", _truncate),
    "manifest edited": ("manifest.json", _edit_meta_value),
}


@pytest.mark.parametrize("case", sorted(CORRUPTIONS))
def test_corrupt_entry_is_a_miss_and_is_replaced(tmp_path, frame, case, caplog):
    name, damage = CORRUPTIONS[case]
    cache.store(KEY, frame, root=tmp_path)
    damage(tmp_path / KEY / name)
    with caplog.at_level("WARNING", logger="laserbench.cache"):
        assert cache.load(KEY, root=tmp_path) is None
    assert "discarded corrupt entry" in caplog.text
    assert entries(tmp_path) == []  # quarantined and deleted
    cache.store(KEY, frame, root=tmp_path)
    assert_same_frame(frame, cache.load(KEY, root=tmp_path))


def test_store_over_a_corrupt_entry_replaces_it(tmp_path, frame):
    cache.store(KEY, frame, root=tmp_path)
    _flip_byte(tmp_path / KEY / "arrays.npz")
    cache.store(KEY, frame, root=tmp_path)  # no load in between
    assert_same_frame(frame, cache.load(KEY, root=tmp_path))
    (tmp_path / "x").mkdir()
    stray = tmp_path / "x"
    key2 = cache.cache_key("other", {}, {}, 0)
    stray.rename(tmp_path / key2)  # an empty folder squatting on a key
    assert cache.load(key2, root=tmp_path) is None
    cache.store(key2, frame, root=tmp_path)
    assert cache.load(key2, root=tmp_path) is not None


def test_old_format_is_a_miss(tmp_path, frame, monkeypatch):
    cache.store(KEY, frame, root=tmp_path)
    monkeypatch.setattr(cache, "FORMAT", cache.FORMAT + 1)
    assert cache.load(KEY, root=tmp_path) is None


# ----------------------------------------------------------------------------------- concurrency


def test_concurrent_stores_of_one_key_leave_one_valid_entry(tmp_path, frame):
    barrier = threading.Barrier(4)
    errors: list[BaseException] = []

    def writer():
        try:
            barrier.wait()
            cache.store(KEY, frame, root=tmp_path)
        except BaseException as exc:  # surfaced below
            errors.append(exc)

    threads = [threading.Thread(target=writer) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert entries(tmp_path) == [KEY]  # no temp folders left
    assert_same_frame(frame, cache.load(KEY, root=tmp_path))


def test_stale_temp_folders_are_swept(tmp_path, frame):
    stale = tmp_path / f"{KEY}.tmp-dead"
    stale.mkdir()
    (stale / "arrays.npz").write_bytes(b"partial")
    os.utime(stale, (0, 0))
    assert cache.load(KEY, root=tmp_path) is None  # a temp folder is never an entry
    cache.store(KEY, frame, root=tmp_path)
    assert entries(tmp_path) == [KEY]


# ------------------------------------------------------------------------------------- warm path


def test_cache_hit_in_fresh_process_imports_no_mitsuba(tmp_path, frame):
    cache.store(KEY, frame, root=tmp_path)
    digest = hashlib.sha256(
        frame.frame.tobytes() + frame.laser.tobytes() + frame.ambient.tobytes()
    ).hexdigest()
    script = (
        "import hashlib, sys\n"
        "from bench.pipeline.frames import render_cache as cache\n"
        f"f = cache.load({KEY!r}, root={str(tmp_path)!r})\n"
        "assert f is not None, 'miss'\n"
        "print(hashlib.sha256(f.frame.tobytes() + f.laser.tobytes() + f.ambient.tobytes()).hexdigest())\n"
        "print(sorted(m for m in ('mitsuba', 'drjit', 'numba') if m in sys.modules))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=60, check=True
    )
    lines = out.stdout.split()
    assert lines[0] == digest
    assert out.stdout.strip().splitlines()[1] == "[]"


def _store_after(root, frame, barrier):
    barrier.wait()
    cache.store(KEY, frame, root=root)


@pytest.mark.skipif("fork" not in __import__("multiprocessing").get_all_start_methods(), reason="needs fork")
def test_concurrent_stores_from_processes(tmp_path, frame):
    import multiprocessing

    ctx = multiprocessing.get_context("fork")
    barrier = ctx.Barrier(3)
    procs = [ctx.Process(target=_store_after, args=(tmp_path, frame, barrier)) for _ in range(3)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(30)
    assert [p.exitcode for p in procs] == [0, 0, 0]
    assert entries(tmp_path) == [KEY]
    assert_same_frame(frame, cache.load(KEY, root=tmp_path))


# ------------------------------------------------------------------------- writing frame folders


def test_write_frame_skips_an_identical_folder_and_repairs_a_damaged_one(tmp_path):
    from bench.pipeline.frames.frame import FRAME_FILES, WRITTEN_RECORD, write_frame

    f = analytic_frame(resolve("textbook_profile"))
    out = write_frame(f, tmp_path / "scene", key=KEY)
    first = {n: (out / n).read_bytes() for n in FRAME_FILES}
    stamps = {n: (out / n).stat().st_mtime_ns for n in FRAME_FILES}
    write_frame(f, out, key=KEY)
    assert {n: (out / n).stat().st_mtime_ns for n in FRAME_FILES} == stamps  # nothing rewritten
    (out / "frame.png").write_bytes(b"damaged")
    (out / "truth.csv").unlink()
    write_frame(f, out, key=KEY)
    assert {n: (out / n).read_bytes() for n in FRAME_FILES} == first
    other = cache.cache_key("63dc26b1531af559", {"spp": 8}, {"numpy": "2.4"}, 1)
    write_frame(f, out, key=other)  # another frame: written again, under its own key
    assert json.loads((out / WRITTEN_RECORD).read_text())["key"] == other
