"""Children a plugin starts in a session of its own end with its worker (issue 25.15):
``bench.pipeline.isolation.handle`` tracks the worker's process tree, not only its group."""

from __future__ import annotations

import time

import numpy as np
import pytest

from bench.pipeline.isolation.runner import ExtractorRunner
from tests.hostile_plugins import sessions


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except FileNotFoundError:
        return False


def _frame() -> np.ndarray:
    rows = np.arange(48, dtype=np.float64)[:, None]
    return np.rint(10 + 200 * np.exp(-0.5 * ((rows - 20.3) / 2.0) ** 2) * np.ones((1, 64))).astype(np.uint8)


@pytest.mark.parametrize("name", ["new_session", "double_fork"])
def test_children_in_a_new_session_end_with_the_worker(tmp_path, monkeypatch, name):
    mark = tmp_path / "pids"
    monkeypatch.setenv("LASERBENCH_TEST_MARK", str(mark))
    r = ExtractorRunner([name], isolate=True, probe=False, loader=sessions.load, trust=lambda n: False)
    try:
        assert r.run(name, _frame()).status == "ok"
        assert r.run(name, _frame()).status == "ok"
        children = [int(p) for p in mark.read_text().split()]
        assert len(children) == 2 and all(_alive(p) for p in children)
    finally:
        r.close()
    deadline = time.monotonic() + 5
    while any(_alive(p) for p in children) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [p for p in children if _alive(p)]
