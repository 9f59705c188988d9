"""``laserbench cache info|prune`` (bench/cli/cache.py): messages and exit codes."""

from __future__ import annotations

import os
import time

from tests.helpers.cli import assert_clean_failure, laserbench_inprocess


def test_info_and_prune(tmp_path):
    entry = tmp_path / ("ab" * 32)
    entry.mkdir()
    (entry / "arrays.npz").write_bytes(b"x" * 2000)
    t = time.time() - 40 * 86400
    os.utime(entry / "arrays.npz", (t, t))
    rc, out, err = laserbench_inprocess("cache", "info", "--cache", tmp_path)
    assert rc == 0, err
    assert "1 entries" in out and "2.0 kB" in out and "frame: 1" in out
    rc, out, err = laserbench_inprocess("cache", "prune", "--older-than", "30", "--cache", tmp_path)
    assert rc == 0, err
    assert "removed 1 entries" in out and not entry.exists()


def test_prune_needs_a_limit_and_refuses_a_bad_one(tmp_path):
    rc, out, err = laserbench_inprocess("cache", "prune", "--cache", tmp_path)
    assert_clean_failure(rc, out, err, "--older-than", "--max-size")
    rc, out, err = laserbench_inprocess("cache", "prune", "--max-size", "nan", "--cache", tmp_path)
    assert_clean_failure(rc, out, err, "--max-size")
