"""The worker process (child side): load one plugin, then serve extract requests until told to stop.

:func:`worker_main` is the entry point the runner spawns (multiprocessing *spawn* context). The
worker runs in a session of its own (the parent kills its process group whole, so processes a
plugin forks end with it), dies with its parent, ignores Ctrl-C (the parent decides), sends what
the plugin prints to a log file the parent reads back, and limits the address space a call may
add (``RLIMIT_AS``) so a runaway allocation is a ``MemoryError`` (status ``oom``).
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable
from multiprocessing import connection as mp_connection

from bench.pipeline.isolation.framing import loads, recv_frames, send
from bench.pipeline.isolation.outcomes import call_extractor, exception_line
from extractors.base import Extractor

__all__ = ["worker_main"]


def _vm_size_bytes() -> int:
    """Current virtual address-space size of this process (Linux), 0 if unknown."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def _watch_parent(parent_pid: int) -> None:
    """Exit when the parent is gone (backs up PR_SET_PDEATHSIG, which is tied to a thread)."""
    while True:
        time.sleep(1.0)
        if os.getppid() != parent_pid:
            kill_processes(descendants(os.getpid()))  # children in sessions of their own
            with contextlib.suppress(OSError):
                os.killpg(0, signal.SIGKILL)  # the worker's session: it and the plugin's children
            os._exit(70)


def descendants(pid: int) -> list[tuple[int, float]]:
    """Every live descendant of process ``pid`` as (pid, start time), [] without psutil.

    The start time tells a descendant from a later process that reuses its pid. Through the
    process tree, not the process group: a plugin's child that starts a session of its own
    (``setsid``, ``start_new_session=True``, a double fork, which the worker reaps as a
    subreaper) leaves the worker's group but not its tree.
    """
    try:
        import psutil
    except ImportError:
        return []
    try:
        return [(c.pid, c.create_time()) for c in psutil.Process(pid).children(recursive=True)]
    except (psutil.Error, OSError):
        return []


def kill_processes(tracked) -> None:
    """SIGKILL each (pid, start time) of :func:`descendants` still running as that same process."""
    try:
        import psutil
    except ImportError:
        return
    for pid, started in tracked:
        with contextlib.suppress(psutil.Error, OSError):
            proc = psutil.Process(pid)
            if proc.create_time() == started:
                proc.kill()


def _become_subreaper() -> None:
    """Orphaned descendants (a double fork) are reparented to this worker, not to init, so they
    stay in its process tree where :func:`descendants` finds them."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(Exception):
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(36, 1, 0, 0, 0)  # 36 = PR_SET_CHILD_SUBREAPER


def _die_with_parent(parent_pid: int, tie_to_thread_ok: bool) -> None:
    if tie_to_thread_ok and sys.platform.startswith("linux"):
        # PDEATHSIG fires when the spawning *thread* ends, so it is only set when the runner
        # lives on the main thread; the watchdog thread covers the other cases.
        with contextlib.suppress(Exception):
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # 1 = PR_SET_PDEATHSIG
    if os.getppid() != parent_pid:
        os._exit(70)
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True).start()


def worker_main(
    conn: mp_connection.Connection,
    name: str,
    loader: Callable[[str], Extractor],
    memory_bytes: int | None,
    log_path: str,
    extra_sys_path: list[str],
    parent_pid: int,
    parent_on_main_thread: bool,
) -> None:
    """Entry point of a worker process: load the plugin once, then serve extract requests."""
    # A session of its own: whatever the plugin forks stays in this process group, which the
    # parent kills whole when the worker ends (a child left behind would hold files and pipes).
    with contextlib.suppress(OSError):
        os.setsid()
    _become_subreaper()
    _die_with_parent(parent_pid, parent_on_main_thread)
    # Ctrl-C goes to the whole process group; the parent decides, the worker must not die mid-call.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # Plugin prints and fault-handler dumps go to a per-worker log the parent reads back.
    log_fd = os.open(log_path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o600)
    os.dup2(log_fd, 1)
    os.dup2(log_fd, 2)
    sys.stdout = os.fdopen(1, "w", buffering=1, closefd=False)
    sys.stderr = os.fdopen(2, "w", buffering=1, closefd=False)
    import faulthandler

    faulthandler.enable(file=sys.stderr, all_threads=False)
    sys.path[:0] = [p for p in extra_sys_path if p not in sys.path]
    try:
        extractor = loader(name)
    except BaseException as exc:
        send(
            conn,
            ("load_error", "failed", f"loading {name!r}: {exception_line(exc)}", traceback.format_exc()),
        )
        return
    if memory_bytes is not None:
        import resource

        # Limit what a call may add on top of the loaded worker's footprint (Python, numpy, the
        # plugin's libraries and their address-space reservations differ between machines).
        limit = _vm_size_bytes() + memory_bytes
        with contextlib.suppress(ValueError, OSError):
            resource.setrlimit(resource.RLIMIT_AS, (limit, resource.getrlimit(resource.RLIMIT_AS)[1]))
    send(conn, ("ready", os.getpid()))
    while True:
        try:
            frames = recv_frames(conn)
        except (EOFError, OSError):
            return  # parent gone or closed the pipe
        try:
            request = loads(*frames)
        except Exception as exc:  # e.g. a parameter whose class the worker cannot import
            send(conn, ("done", "failed", None, math.nan, f"cannot read the call: {exception_line(exc)}", ""))
            continue
        if request[0] == "stop":
            return
        _, image, roi, saturation_level, params = request
        sys.stdout.flush()
        status, result, seconds, message, log = call_extractor(
            extractor, image, roi, saturation_level, params
        )
        sys.stdout.flush()
        sys.stderr.flush()
        try:
            send(conn, ("done", status, result, seconds, message, log))
        except MemoryError:
            send(conn, ("done", "oom", None, seconds, "MemoryError while sending the result", ""))
        except (EOFError, OSError):
            return
