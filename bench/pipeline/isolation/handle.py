"""The parent's handle of one persistent worker process: start it, hand it a call, collect the
answer or classify how it ended (``timeout``, ``crashed``, ``oom``), read back what it printed, and
kill it with every process it forked.

What happens in the child is :mod:`bench.pipeline.isolation.worker`; the policy across calls
(respawn, strikes, quarantine, probing) is :class:`bench.pipeline.isolation.runner.ExtractorRunner`'s.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import multiprocessing
import os
import pickle
import signal
import tempfile
import threading
import time
from collections.abc import Callable, Iterable
from multiprocessing import connection as mp_connection

import numpy as np

from bench.pipeline.isolation import DEFAULT_TIMEOUT_S
from bench.pipeline.isolation.framing import recv, send
from bench.pipeline.isolation.outcomes import HARD_STATUSES, CallOutcome
from bench.pipeline.isolation.worker import descendants, kill_processes, worker_main
from extractors.base import Extractor

__all__ = ["LOG_TAIL_BYTES", "LOG_TAIL_CHARS", "WorkerHandle"]

LOG_TAIL_CHARS = 20_000  # cap on captured worker output carried in one outcome
#: Bytes of a worker's log read back per call: the kept tail only, however much the plugin printed
#: (UTF-8 is at most 4 bytes a character).
LOG_TAIL_BYTES = 4 * LOG_TAIL_CHARS


def _signal_name(number: int) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)[:40]


class WorkerHandle:
    """Parent-side handle of one persistent worker process.

    Parameters
    ----------
    name : str
        The extractor the worker serves (registry name).
    loader : callable, optional
        ``loader(name) -> Extractor``, run in the child (must be picklable: a module-level
        function); needed only to :meth:`start` the worker.
    memory_bytes : int or None
        Address space a call may add to the loaded worker's footprint; None for no limit.
    timeout_s : float
        The runner's per-call limit, s (named in a ``timeout`` outcome's message).
    child_sys_path : iterable of str
        Entries prepended to ``sys.path`` in the worker.
    ctx : multiprocessing context, optional
        Default: the *spawn* context (never fork: the parent has LLVM threads).
    """

    def __init__(
        self,
        name: str,
        *,
        loader: Callable[[str], Extractor] | None = None,
        memory_bytes: int | None = None,
        timeout_s: float = DEFAULT_TIMEOUT_S,
        child_sys_path: Iterable[str] = (),
        ctx=None,
    ):
        self.name = name
        self.loader = loader
        self.memory_bytes = memory_bytes
        self.timeout_s = float(timeout_s)
        self.child_sys_path = tuple(str(p) for p in child_sys_path)
        self.ctx = ctx or multiprocessing.get_context("spawn")
        self.process = None
        self.conn: mp_connection.Connection | None = None
        self.killed_by_us = False
        self.log_fd: int | None = None
        self.log_path: str | None = None
        #: (pid, start time) of every descendant seen: killed with the worker, wherever they went.
        self.tracked: set[tuple[int, float]] = set()

    @property
    def alive(self) -> bool:
        return self.process is not None and self.process.is_alive()

    def start(self) -> None:
        """Launch the process (non-blocking; :meth:`wait_ready` collects the handshake)."""
        ctx = self.ctx
        self._close_log()
        # A fresh log per worker process; the parent keeps it open and unlinks the name once the
        # child has opened it, so nothing is left in /tmp even if the parent is SIGKILLed later.
        self.log_fd, self.log_path = tempfile.mkstemp(prefix=f"laserbench-{_safe(self.name)}-", suffix=".log")
        parent_conn, child_conn = ctx.Pipe(duplex=True)
        self.process = ctx.Process(
            target=worker_main,
            name=f"laserbench-worker-{self.name}",
            args=(
                child_conn,
                self.name,
                self.loader,
                self.memory_bytes,
                self.log_path,
                list(self.child_sys_path),
                os.getpid(),
                threading.current_thread() is threading.main_thread(),
            ),
            daemon=True,
        )
        self.killed_by_us = False
        self.process.start()
        child_conn.close()
        self.conn = parent_conn

    def read_log(self) -> str:
        """New worker output since the last read (tail-capped).

        Only the last ``LOG_TAIL_BYTES`` are read, so a plugin printing hundreds of MB costs the
        bench no memory; the file is then emptied (the worker appends, so it writes on from 0).
        """
        if self.log_fd is None:
            return ""
        try:
            size = os.fstat(self.log_fd).st_size
            if size == 0:
                return ""  # the common case: a quiet plugin
            start = max(0, size - LOG_TAIL_BYTES)
            data = os.pread(self.log_fd, size - start, start)
            os.ftruncate(self.log_fd, 0)
        except OSError:
            return ""
        text = data.decode("utf-8", "replace")
        cut = start > 0 or len(text) > LOG_TAIL_CHARS
        return "...\n" + text[-LOG_TAIL_CHARS:] if cut else text

    def wait_ready(self, deadline: float) -> CallOutcome | None:
        """Collect the start-up handshake; None when ready, else the outcome that ended it."""
        t0 = time.perf_counter()
        reply = self._wait_reply(deadline)
        self._unlink_log()  # the child has opened it by now, or never will
        if isinstance(reply, CallOutcome):
            self.kill()
            return dataclasses.replace(
                reply, message=f"while loading: {reply.message}", wall_seconds=time.perf_counter() - t0
            )
        if reply[0] == "ready":
            self.read_log()  # import-time chatter is not part of any call
            return None
        _, status, message, log = reply
        self.kill()
        return CallOutcome(status, None, math.nan, time.perf_counter() - t0, message, log + self.read_log())

    def submit(self, image: np.ndarray, roi, saturation_level, params) -> None:
        send(self.conn, ("extract", image, roi, saturation_level, dict(params or {})))

    def collect(self, deadline: float, t_submit: float) -> CallOutcome:
        reply = self._wait_reply(deadline)
        wall = time.perf_counter() - t_submit
        if isinstance(reply, CallOutcome):
            self.kill()
            return dataclasses.replace(reply, wall_seconds=wall)
        _, status, result, seconds, message, log = reply
        self._track()  # what this call started, before the worker can die and orphan it
        extra = self.read_log()
        log = "\n".join(part for part in (log, extra) if part)
        if status in HARD_STATUSES:
            self.kill()  # e.g. after MemoryError the interpreter state is suspect
        return CallOutcome(status, result, seconds, wall, message, log)

    def _wait_reply(self, deadline: float):
        """Next message from the worker, or a CallOutcome for timeout / death / broken pipe."""
        timeout = self.timeout_s
        ready = mp_connection.wait(
            [self.conn, self.process.sentinel], max(0.0, deadline - time.perf_counter())
        )
        if self.conn in ready:
            try:
                return recv(self.conn)
            except (EOFError, OSError, pickle.UnpicklingError):
                pass  # died while answering: classify by exit status below
        if not ready:
            self.kill()
            return CallOutcome(
                "timeout", None, math.nan, 0.0, f"no answer within {timeout:g} s", self.read_log()
            )
        self.process.join(1.0)
        return self._death_outcome()

    def _death_outcome(self) -> CallOutcome:
        code = self.process.exitcode
        log = self.read_log()
        if code is None:
            self.kill()
            return CallOutcome(
                "crashed", None, math.nan, 0.0, "worker closed its pipe without answering", log
            )
        if code < 0:
            sig = -code
            if sig == signal.SIGKILL and not self.killed_by_us:
                msg = "killed by SIGKILL (not by the runner: most likely the kernel OOM killer)"
                return CallOutcome("oom", None, math.nan, 0.0, msg, log)
            return CallOutcome("crashed", None, math.nan, 0.0, f"killed by {_signal_name(sig)}", log)
        return CallOutcome(
            "crashed", None, math.nan, 0.0, f"worker exited without answering (exit code {code})", log
        )

    def kill(self) -> None:
        if self.process is None:
            return
        if self.process.is_alive():
            self._track()
            self.killed_by_us = True
            self.process.kill()
        self.process.join(5.0)
        self._kill_group()
        kill_processes(self.tracked)
        self.tracked.clear()
        with contextlib.suppress(Exception):
            self.conn.close()
        with contextlib.suppress(Exception):
            self.process.close()
        self.process = None
        self.conn = None

    def _track(self) -> None:
        """Remember the worker's descendants now (the process tree: sessions of their own too)."""
        if self.process is not None and self.process.pid is not None:
            self.tracked.update(descendants(self.process.pid))

    def _kill_group(self) -> None:
        """SIGKILL what is left of the worker's process group (its session, see ``worker_main``):
        processes a plugin forked outlive the worker otherwise."""
        pid = self.process.pid if self.process is not None else None
        if pid is None:
            return
        with contextlib.suppress(OSError):  # ESRCH: nothing left (or setsid never ran)
            os.killpg(pid, signal.SIGKILL)

    def stop(self) -> None:
        """Polite shutdown, then kill."""
        if self.alive:
            with contextlib.suppress(Exception):
                send(self.conn, ("stop",))
            self.process.join(0.5)
        self.kill()
        self._close_log()

    def _unlink_log(self) -> None:
        if self.log_path is not None:
            with contextlib.suppress(OSError):
                os.unlink(self.log_path)
            self.log_path = None

    def _close_log(self) -> None:
        self._unlink_log()
        if self.log_fd is not None:
            with contextlib.suppress(OSError):
                os.close(self.log_fd)
            self.log_fd = None
