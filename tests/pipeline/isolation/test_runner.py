"""Tests for bench/pipeline/isolation/runner.py: hostile plugins in spawned workers, each labelled correctly.

One module-scoped runner holds (almost) all fixture plugins so the spawn start-up and the probe
timeout are paid once; tests that need a fresh runner keep it to one or two workers.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from bench.model.line_frames import probe_frame as probe_image
from bench.pipeline.isolation.runner import STATUSES, CallOutcome, ExtractorRunner
from extractors.base import ExtractorInputError, LineResult
from tests.helpers.paths import ROOT as REPO_ROOT
from tests.hostile_plugins import BIG_WIDTH, PLUGINS, load, trust_good_only
from tests.hostile_plugins.good import centroid_rows

TIMEOUT_S = 2.0
MEMORY_MB = 512  # hog_1g needs 1 GiB: only this limit makes it fail


def _frame(height: int = 480, width: int = 640) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian laser line, sigma 2 px, peak 200 counts on 10: (H, W) uint8 and (W,) true rows."""
    cols = np.arange(width, dtype=np.float64)
    centre = 0.5 * height + 0.3 + 0.01 * cols
    rows = np.arange(height, dtype=np.float64)[:, None]
    image = 10.0 + 200.0 * np.exp(-0.5 * ((rows - centre[None, :]) / 2.0) ** 2)
    return np.rint(image).astype(np.uint8), centre


def _gone(pid: int) -> bool:
    """True when ``pid`` no longer runs (absent or a zombie awaiting its reaper)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] in ("Z", "X")
    except FileNotFoundError:
        return True


def _wait_gone(pid: int, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if _gone(pid):
            return True
        time.sleep(0.05)
    return _gone(pid)


@pytest.fixture(scope="module")
def mark_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("runner") / "segfault_calls.txt"
    old = os.environ.get("LASERBENCH_TEST_MARK")
    os.environ["LASERBENCH_TEST_MARK"] = str(path)  # inherited by the spawned workers
    yield path
    if old is None:
        os.environ.pop("LASERBENCH_TEST_MARK", None)
    else:
        os.environ["LASERBENCH_TEST_MARK"] = old


@pytest.fixture(scope="module")
def runner(mark_file):
    with ExtractorRunner(
        list(PLUGINS),
        timeout_s=TIMEOUT_S,
        memory_mb=MEMORY_MB,
        loader=load,
        trust=trust_good_only,
        child_sys_path=[str(REPO_ROOT)],
    ) as r:
        yield r


# ----------------------------------------------------------------------------- probe + labels

HARD_CASES = {
    "segfault": ("crashed", "SIGSEGV"),
    "abort": ("crashed", "SIGABRT"),
    "exit3": ("crashed", "exit code 3"),
    "spin": ("timeout", "within 2 s"),
    "hog": ("oom", "MemoryError"),
    "hog_1g": ("oom", "Unable to allocate 1.00 GiB"),
}


@pytest.mark.parametrize("name", sorted(HARD_CASES))
def test_hard_failures_are_labelled_and_quarantined_at_probe(runner, name):
    status, fragment = HARD_CASES[name]
    probe = runner.probe_outcomes[name]
    assert probe.status == status
    assert fragment in probe.message
    assert "\n" not in probe.message
    assert probe.result is None
    # A MemoryError is reported by the worker, which timed the call; the others never answered.
    assert math.isfinite(probe.seconds) if status == "oom" else math.isnan(probe.seconds)
    if status != "timeout":
        assert probe.wall_seconds < 0.5 * TIMEOUT_S  # noticed at once, not at the probe deadline
    assert runner.status(name) == "quarantined"
    assert runner.quarantined[name].status == status


def test_fault_handler_dump_lands_in_the_log(runner):
    log = runner.probe_outcomes["segfault"].log
    assert "Segmentation fault" in log
    assert "segfault.py" in log  # the faulting plugin frame, from faulthandler


def test_probe_passes_well_behaved_and_soft_failing_plugins(runner):
    expected = {
        "good_fn": "ok",
        "nan": "ok",
        "raises": "failed",
        "wrong_shape": "invalid_output",
        "crash_on_big": "ok",
        "spin_on_big": "ok",
    }
    assert {n: runner.probe_outcomes[n].status for n in expected} == expected
    assert "good" not in runner.probe_outcomes  # trusted: in-process, not probed
    for name in expected:
        assert name not in runner.quarantined


def test_quarantined_plugin_returns_at_once_without_running(runner, mark_file):
    image, _ = _frame()
    outcomes = [runner.run("segfault", image) for _ in range(3)]
    for outcome in outcomes:
        assert outcome.status == "crashed" and outcome.quarantined
        assert outcome.message.startswith("quarantined: probe: killed by SIGSEGV")
        assert outcome.wall_seconds < 0.05
    assert runner.worker_pid("segfault") is None
    assert mark_file.read_text().splitlines() == ["segfault ran"]  # the probe, and only the probe


# ----------------------------------------------------------------------------- good plugins


def test_good_plugins_return_right_rows_next_to_hostile_ones(runner):
    image, truth = _frame()
    expected = centroid_rows(image)
    assert np.max(np.abs(expected - truth)) < 0.3  # the fixture itself is sound (half-max bias)
    for name, isolated in (("good", False), ("good_fn", True)):
        outcome = runner.run(name, image)
        assert outcome.status == "ok", outcome.message
        assert runner.is_isolated(name) is isolated
        assert isinstance(outcome.result, LineResult)
        assert outcome.result.rows.dtype == np.float64 and outcome.result.rows.shape == (640,)
        np.testing.assert_array_equal(outcome.result.rows, expected)
        assert 0.0 < outcome.seconds <= outcome.wall_seconds


def test_isolated_worker_is_persistent_across_frames(runner):
    image, _ = _frame()
    pid = runner.worker_pid("good_fn")
    assert pid is not None and pid != os.getpid()
    outcomes = [runner.run("good_fn", image) for _ in range(5)]
    assert all(o.status == "ok" for o in outcomes)
    assert runner.worker_pid("good_fn") == pid
    # IPC of a 640x480 frame is milliseconds, not a process start-up.
    assert min(o.wall_seconds - o.seconds for o in outcomes) < 0.05


# ----------------------------------------------------------------------------- soft failures

SOFT_CASES = {
    "raises": ("failed", "ValueError: fixture refuses a frame 640 px wide"),
    "wrong_shape": ("invalid_output", "shape (639,), expected (640,)"),
    "bad_lineresult": ("invalid_output", "LineResult.peak has shape (642,)"),
    "returns_none": ("invalid_output", "returned NoneType"),
}


@pytest.mark.parametrize("name", sorted(SOFT_CASES))
def test_soft_failures_keep_the_worker(runner, name):
    status, fragment = SOFT_CASES[name]
    image, _ = _frame()
    pid = runner.worker_pid(name)
    outcome = runner.run(name, image)
    assert outcome.status == status
    assert fragment in outcome.message
    assert outcome.result is None and not outcome.quarantined
    assert outcome.seconds >= 0.0  # measured in the worker: it answered
    assert runner.worker_pid(name) == pid
    assert runner.status(name) == "isolated"


def test_exception_traceback_is_kept_in_log(runner):
    outcome = runner.run("raises", _frame()[0])
    assert "Traceback" in outcome.log and "_inner" in outcome.log and "raises.py" in outcome.log


def test_nan_everywhere_is_ok(runner):
    outcome = runner.run("nan", _frame()[0])
    assert outcome.status == "ok"
    assert outcome.result.rows.shape == (640,) and np.isnan(outcome.result.rows).all()


def test_unknown_parameter_is_a_failed_call(runner):
    outcome = runner.run("good_fn", _frame()[0], params={"threshold": 3})
    assert outcome.status == "failed"
    assert "unknown parameter" in outcome.message and "threshold" in outcome.message
    unsendable = runner.run("good_fn", _frame()[0], params={"threshold": lambda: 3})
    assert unsendable.status == "failed" and unsendable.message.startswith("cannot send the call")
    assert runner.run("good_fn", _frame()[0]).status == "ok"  # the worker is unaffected


def test_worker_output_is_captured_in_log(runner):
    outcome = runner.run("chatty", _frame(64 + BIG_WIDTH, 40)[0])
    assert outcome.status == "ok"
    assert "chatty saw a frame of shape (128, 40)" in outcome.log
    assert "chatty warning on stderr" in outcome.log
    assert runner.run("nan", _frame()[0]).log == ""  # no stale output carried to other calls


# ----------------------------------------------------------------------------- real-frame failures


def test_crash_on_a_real_frame_quarantines_from_then_on(runner):
    small = _frame(16, 32)[0]
    assert runner.run("crash_on_big", small).status == "ok"
    crash = runner.run("crash_on_big", _frame()[0])
    assert crash.status == "crashed" and "SIGSEGV" in crash.message and not crash.quarantined
    assert runner.status("crash_on_big") == "quarantined"
    later = runner.run("crash_on_big", small)
    assert later.status == "crashed" and later.quarantined and later.wall_seconds < 0.05


def test_timeout_on_a_real_frame_restarts_the_worker(runner):
    small = _frame(16, 32)[0]
    pid = runner.worker_pid("spin_on_big")
    t0 = time.perf_counter()
    outcome = runner.run("spin_on_big", _frame()[0])
    elapsed = time.perf_counter() - t0
    assert outcome.status == "timeout" and math.isnan(outcome.seconds)
    assert TIMEOUT_S <= elapsed < TIMEOUT_S + 2.0
    assert _wait_gone(pid, 2.0)  # the hung worker was killed
    again = runner.run("spin_on_big", small)
    assert again.status == "ok"
    np.testing.assert_array_equal(again.result.rows, centroid_rows(small))
    assert runner.worker_pid("spin_on_big") not in (None, pid)
    assert runner.status("spin_on_big") == "isolated"  # one timeout is a strike, not quarantine


def test_repeated_timeouts_quarantine_after_max_strikes():
    big = _frame(8, BIG_WIDTH + 1)[0]
    with ExtractorRunner(
        ["spin_on_big"], timeout_s=0.4, max_strikes=2, probe=False, loader=load, trust=trust_good_only
    ) as r:
        first = r.run("spin_on_big", big)
        assert first.status == "timeout" and r.status("spin_on_big") == "isolated-idle"
        second = r.run("spin_on_big", big)  # respawned, times out again: second strike
        assert second.status == "timeout" and r.status("spin_on_big") == "quarantined"
        third = r.run("spin_on_big", big)
        assert third.quarantined and third.status == "timeout" and "2 in a row" in third.message
        assert third.wall_seconds < 0.05


def test_memory_limit_is_what_stops_hog_1g():
    # Without the child's RLIMIT_AS the same 1 GiB allocation succeeds (in-process, no limit).
    with ExtractorRunner(["hog_1g"], isolate=False, loader=load, trust=trust_good_only) as r:
        assert r.run("hog_1g", _frame(16, 32)[0]).status == "ok"


# ----------------------------------------------------------------------------- in-process path


def test_in_process_errors_are_caught_too():
    image, _ = _frame()
    with ExtractorRunner(
        ["good", "raises", "wrong_shape", "returns_none"], isolate=False, loader=load, trust=trust_good_only
    ) as r:
        assert all(r.status(n) == "in-process" for n in r.names)
        assert r.worker_pid("raises") is None
        got = {n: r.run(n, image).status for n in r.names}
        assert got == {
            "good": "ok",
            "raises": "failed",
            "wrong_shape": "invalid_output",
            "returns_none": "invalid_output",
        }
        assert "Traceback" in r.run("raises", image).log


def test_caller_errors_raise_instead_of_becoming_outcomes():
    with ExtractorRunner(["good"], loader=load, trust=trust_good_only) as r:
        with pytest.raises(ValueError, match="'nope' is not one of"):
            r.run("nope", probe_image())
        with pytest.raises(ExtractorInputError, match="2-D"):
            r.run("good", np.zeros((2, 3, 4)))
    with pytest.raises(ValueError, match="closed"):
        r.run("good", probe_image())
    with pytest.raises(ValueError, match="timeout_s"):
        ExtractorRunner(["good"], timeout_s=0, loader=load, trust=trust_good_only)
    with pytest.raises(ValueError, match="isolate"):
        ExtractorRunner(["good"], isolate=["other"], loader=load, trust=trust_good_only)


def test_outcome_statuses_are_the_documented_set():
    assert STATUSES == ("ok", "failed", "crashed", "timeout", "oom", "invalid_output")
    outcome = CallOutcome("ok", None, 0.1, 0.2, "")
    assert outcome.ok and not outcome.quarantined and outcome.log == ""


# ----------------------------------------------------------------------------- process hygiene


def test_close_stops_workers():
    r = ExtractorRunner(["nan"], probe=False, loader=load, trust=trust_good_only)
    pid = r.worker_pid("nan")
    assert pid is not None and not _gone(pid)
    r.close()
    assert _wait_gone(pid, 2.0)
    r.close()  # idempotent


def test_workers_die_with_a_killed_parent(tmp_path):
    # The parent is SIGKILLed (no atexit, no close) while its worker spins in a C-free loop.
    script = tmp_path / "parent.py"
    script.write_text(
        textwrap.dedent(
            """
            import sys
            import numpy as np
            from bench.pipeline.isolation.runner import ExtractorRunner
            from tests.hostile_plugins import load, trust_good_only

            if __name__ == "__main__":
                r = ExtractorRunner(["spin"], probe=False, timeout_s=60, loader=load, trust=trust_good_only)
                print(r.worker_pid("spin"), flush=True)
                r.run("spin", np.zeros((4, 4), np.uint8))
            """
        )
    )
    env = dict(os.environ, PYTHONPATH=str(REPO_ROOT))
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True, env=env)
    try:
        worker_pid = int(parent.stdout.readline())
        time.sleep(0.3)  # let the call reach the spinning plugin
        assert not _gone(worker_pid)
    finally:
        parent.send_signal(signal.SIGKILL)
        parent.wait(10)
    assert _wait_gone(worker_pid, 3.0)


def test_real_registry_runs_entry_point_plugins_isolated(tmp_path):
    # A fake installed distribution exposes two fixture plugins through the real entry-point
    # group; a fresh interpreter avoids any entry-point cache in this process, and its spawned
    # workers find the dist-info through the inherited sys.path.
    pytest.importorskip("extractors.registry")
    dist = tmp_path / "laserbench_hostile_fixture-0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: laserbench-hostile-fixture\nVersion: 0\n")
    (dist / "entry_points.txt").write_text(
        "[laserbench.extractors]\n"
        "fixture_segv = tests.hostile_plugins.segfault:extract\n"
        "fixture_good = tests.hostile_plugins.good:centroid_rows\n"
    )
    script = textwrap.dedent(
        """
        import json
        import numpy as np
        from bench.pipeline.isolation.runner import ExtractorRunner

        if __name__ == "__main__":
            with ExtractorRunner(["fixture_segv", "fixture_good", "cog"], timeout_s=20) as r:
                image = np.zeros((8, 8), np.uint8)
                image[3] = 100
                good = r.run("fixture_good", image)
                cog = r.run("cog", image)
                print(json.dumps({
                    "isolated": [r.is_isolated(n) for n in r.names],
                    "probe": {n: o.status for n, o in r.probe_outcomes.items()},
                    "good": [good.status, good.result.rows.tolist() if good.ok else good.message],
                    "cog": [cog.status, cog.message],
                }))
        """
    )
    (tmp_path / "parent.py").write_text(script)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), str(REPO_ROOT)]))
    env.pop("LASERBENCH_TEST_MARK", None)
    done = subprocess.run(
        [sys.executable, str(tmp_path / "parent.py")], capture_output=True, text=True, env=env, timeout=120
    )
    assert done.returncode == 0, done.stderr[-2000:]
    report = json.loads(done.stdout.splitlines()[-1])
    assert report["isolated"] == [True, True, False]  # the built-in runs in-process
    assert report["probe"] == {"fixture_segv": "crashed", "fixture_good": "ok"}
    assert report["good"] == ["ok", [3.0] * 8]
    assert report["cog"] == ["ok", ""]
