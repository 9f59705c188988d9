"""The scan writer's gate: frame k's jobs wait for frame k+1's render, or for the loop's end."""

from __future__ import annotations

import threading
import time

from bench.pipeline.jobs.render_gate import RenderGate


def _waiter(gate: RenderGate, frame: int) -> tuple[threading.Thread, threading.Event]:
    done = threading.Event()

    def run():
        gate.wait(frame)
        done.set()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread, done


def test_a_frames_jobs_wait_for_the_next_render():
    gate = RenderGate()
    gate.begin(0)
    thread, done = _waiter(gate, 0)
    assert not done.wait(0.2)  # frame 0 rendering: its own jobs wait
    gate.begin(1)
    assert done.wait(5)
    thread.join(5)
    t0 = time.perf_counter()
    gate.wait(0)  # an earlier frame never waits again
    assert time.perf_counter() - t0 < 0.1


def test_the_end_of_the_loop_releases_every_job():
    gate = RenderGate()
    gate.begin(3)
    waiting = [_waiter(gate, k) for k in (3, 7)]
    assert not any(done.wait(0.1) for _, done in waiting)
    gate.open_all()  # also what an interrupted scan does, so nothing queued blocks forever
    assert all(done.wait(5) for _, done in waiting)
