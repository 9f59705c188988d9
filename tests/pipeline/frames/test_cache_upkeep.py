"""bench/pipeline/frames/cache_upkeep.py: listing the cache and pruning it by age and size, never a
half-written or recent (in-use) entry."""

from __future__ import annotations

import os
import time

from bench.pipeline.frames import cache_upkeep

KEY = "ab" * 32


def _frame_entry(root, key, size, age_s):
    entry = root / key
    entry.mkdir(parents=True)
    for name in ("arrays.npz", "truth.csv", "manifest.json"):
        (entry / name).write_bytes(b"x" * size)
        t = time.time() - age_s
        os.utime(entry / name, (t, t))
    return entry


def _result(root, key, size, age_s):
    path = root / "results" / f"{key}.npz"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"x" * size)
    t = time.time() - age_s
    os.utime(path, (t, t))
    return path


def test_entries_lists_frames_results_and_skips_unfinished_ones(tmp_path):
    _frame_entry(tmp_path, KEY, 10, 5 * 86400)
    _result(tmp_path, "cd" * 32, 7, 86400)
    (tmp_path / f"{'ef' * 32}.tmp-host.123-abc").mkdir()  # a writer's entry in progress
    (tmp_path / "results" / f".{'ef' * 32}.tmp-host.123-x.npz").write_bytes(b"partial")
    listed = cache_upkeep.entries(tmp_path)
    assert [(e.kind, e.bytes) for e in listed] == [("frame", 30), ("result", 7)]


def test_prune_by_age_then_size_keeps_recent_and_unfinished_entries(tmp_path):
    old = _frame_entry(tmp_path, KEY, 100, 10 * 86400)
    mid = _result(tmp_path, "cd" * 32, 100, 3 * 86400)
    young = _result(tmp_path, "ef" * 32, 100, 2 * 86400)
    recent = _result(tmp_path, "01" * 32, 1000, 1)  # in use by a running job
    unfinished = tmp_path / f"{'23' * 32}.tmp-host.1-x"
    unfinished.mkdir()
    removed, kept = cache_upkeep.prune(tmp_path, older_than_s=7 * 86400)
    assert [e.path for e in removed] == [old] and not old.exists()
    removed, kept = cache_upkeep.prune(tmp_path, max_bytes=1150)
    assert [e.path for e in removed] == [mid]
    assert young.exists() and recent.exists() and unfinished.exists()
    removed, _ = cache_upkeep.prune(tmp_path, max_bytes=0)
    assert [e.path for e in removed] == [young] and recent.exists()
    assert not [p for p in tmp_path.iterdir() if ".prune-" in p.name]
