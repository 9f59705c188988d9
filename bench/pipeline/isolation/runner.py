"""Crash-isolated execution of extractor plugins.

Third-party extractors are untrusted code: they may segfault, abort, hang, exhaust memory or
return garbage. :class:`ExtractorRunner` runs each untrusted plugin in its own persistent worker
process (multiprocessing *spawn* context: the parent has Dr.Jit/LLVM threads, which ``fork``
would copy in an undefined state), with a per-call timeout and an address-space limit, and turns
every way a call can end into one :class:`CallOutcome`:

``ok``
    The plugin returned a valid ``LineResult`` or a ``(W,)`` rows array (NaN-everywhere is ok:
    it means "no line", the scorer handles it).
``failed``
    The plugin raised a Python exception (or could not be loaded); the traceback is in ``log``.
``crashed``
    The worker died without answering: killed by a signal (``SIGSEGV``, ``SIGABRT`` ...; the
    name is in ``message``) or exited on its own (``os._exit(3)`` -> "exit code 3").
``timeout``
    No answer within ``timeout_s``; the worker is killed.
``oom``
    ``MemoryError`` (the child runs under ``RLIMIT_AS``), or the worker was SIGKILLed by
    someone other than the runner, which on Linux is almost always the kernel OOM killer.
``invalid_output``
    The return value is not a ``LineResult``/rows array, has the wrong shape or dtype,
    ``LineResult.validate`` rejects it, or a row lies outside the image: the contract puts rows in
    [-0.5, H - 0.5] (NaN = no line), so ``inf`` or ``1e12`` is garbage, never a score.

Each worker runs in a session of its own, and whenever it ends the runner SIGKILLs its whole
process group, so processes a plugin forks end with it. Only the last 20,000 characters of what a
call prints are read back (a plugin printing hundreds of MB costs the bench nothing).

Workers are spawned once and reused across frames. After ``crashed``/``timeout``/``oom`` the
worker is killed and respawned on the next call. Quarantine: at start-up every isolated plugin is
probed on a tiny synthetic frame; a plugin that crashes, hangs or runs out of memory there is
quarantined, and so is a plugin that crashes on a real frame (or hits ``max_strikes`` timeouts /
ooms in a row). Quarantined calls return the quarantining status at once without running
anything, so a scan always completes.

Trusted built-ins run in-process by default (no IPC cost, but also no timeout or memory limit;
their exceptions are still caught). This is crash isolation, not a security sandbox.
"""

from __future__ import annotations

import atexit
import contextlib
import dataclasses
import math
import os
import pickle
import signal
import struct
import sys
import tempfile
import threading
import time
import traceback
import weakref
from collections.abc import Callable, Collection, Iterable, Mapping
from multiprocessing import connection as mp_connection
from typing import Any

import numpy as np

from extractors.base import Extractor, FunctionExtractor, LineResult, check_image

STATUSES = ("ok", "failed", "crashed", "timeout", "oom", "invalid_output")
#: Statuses after which the worker process is no longer trusted and is respawned.
HARD_STATUSES = frozenset({"crashed", "timeout", "oom"})
#: Probe statuses that quarantine a plugin for the rest of the run.
QUARANTINE_ON_PROBE = frozenset({"crashed", "timeout", "oom"})

_LOG_TAIL_CHARS = 20_000  # cap on captured worker output carried in one outcome
#: Bytes of a worker's log read back per call: the kept tail only, however much the plugin printed
#: (UTF-8 is at most 4 bytes a character).
_LOG_TAIL_BYTES = 4 * _LOG_TAIL_CHARS


@dataclasses.dataclass(frozen=True)
class CallOutcome:
    """How one extractor call ended.

    Attributes
    ----------
    status : str
        One of :data:`STATUSES`.
    result : LineResult or None
        Validated result (fields ``(W,)``: rows/peak/width float64, saturated bool) when
        ``status == "ok"``, else None.
    seconds : float
        Time of the ``extract`` call itself in s, measured inside the worker (no IPC); NaN when
        the worker never reported (crash, timeout, quarantine).
    wall_seconds : float
        Time seen by the caller in s, including IPC and (de)serialisation.
    message : str
        One line: what happened.
    log : str
        Traceback, fault handler dump and anything the worker printed during the call.
    quarantined : bool
        True when the plugin was not run because it is quarantined.
    """

    status: str
    result: LineResult | None
    seconds: float
    wall_seconds: float
    message: str
    log: str = ""
    quarantined: bool = False

    @property
    def ok(self) -> bool:
        return self.status == "ok"


# --------------------------------------------------------------------------- shared helpers


def _one_line(text: str, limit: int = 300) -> str:
    line = " ".join(str(text).split())
    return line if len(line) <= limit else line[: limit - 3] + "..."


def _exception_line(exc: BaseException) -> str:
    return _one_line(f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__)


def _rows_outside_image(rows: np.ndarray, height: int) -> str:
    """One-line reason when a finite-or-infinite row lies outside [-0.5, H - 0.5], else ""."""
    known = rows[~np.isnan(rows)]
    bad = known[(known < -0.5) | (known > height - 0.5)]
    if bad.size == 0:
        return ""
    return (
        f"{bad.size} row(s) outside the image (e.g. {bad[0]!r}); rows must lie in "
        f"[-0.5, {height - 0.5:g}] or be NaN"
    )


def _normalise_output(raw: Any, image: np.ndarray) -> tuple[LineResult | None, str]:
    """Turn a plugin's return value into a validated ``LineResult``, or explain why not.

    Returns ``(result, "")`` or ``(None, one-line reason)``.
    """
    result, reason = _normalise_shape(raw, image)
    if result is not None:
        reason = _rows_outside_image(result.rows, image.shape[0])
        if reason:
            result = None
    return result, reason


def _normalise_shape(raw: Any, image: np.ndarray) -> tuple[LineResult | None, str]:
    width = image.shape[1]
    if isinstance(raw, LineResult):
        try:
            raw.validate(width)
            fields = {
                "rows": np.asarray(raw.rows, dtype=np.float64),
                "peak": np.asarray(raw.peak, dtype=np.float64),
                "width": None if raw.width is None else np.asarray(raw.width, dtype=np.float64),
                "saturated": np.asarray(raw.saturated, dtype=bool),
            }
        except (ValueError, TypeError) as exc:
            return None, _exception_line(exc)
        return LineResult(**fields), ""
    if raw is None or isinstance(raw, str | bytes | Mapping):
        return None, f"returned {type(raw).__name__}, expected LineResult or (W,) rows array"
    try:
        rows = np.asarray(raw)
    except Exception as exc:  # arbitrary objects may fail to convert in arbitrary ways
        return None, f"returned {type(raw).__name__} not convertible to an array ({_exception_line(exc)})"
    if rows.shape != (width,):
        return None, f"returned rows of shape {rows.shape}, expected ({width},)"
    if not (np.issubdtype(rows.dtype, np.floating) or np.issubdtype(rows.dtype, np.integer)):
        return None, f"returned rows of dtype {rows.dtype}, expected float"
    return LineResult.from_rows(rows.astype(np.float64), image), ""


def _call_extractor(
    extractor: Extractor,
    image: np.ndarray,
    roi: tuple[int, int] | None,
    saturation_level: float | None,
    params: Mapping[str, Any],
) -> tuple[str, LineResult | None, float, str, str]:
    """Run one extraction and classify it; never raises (except BaseExceptions we must honour).

    Returns ``(status, result, seconds, message, log)``.
    """
    t0 = time.perf_counter()
    try:
        if isinstance(extractor, FunctionExtractor):
            # Call the bare function so a wrong shape is reported as invalid_output, not as the
            # adapter's ExtractorInputError (which would read as a plugin exception).
            extractor.resolve_params(dict(params))
            raw = extractor.func(image)
        else:
            raw = extractor.extract(image, roi=roi, saturation_level=saturation_level, **params)
        seconds = time.perf_counter() - t0
    except MemoryError as exc:
        seconds = time.perf_counter() - t0
        return "oom", None, seconds, f"MemoryError: {_one_line(str(exc)) or 'out of memory'}", ""
    except Exception as exc:
        seconds = time.perf_counter() - t0
        return "failed", None, seconds, _exception_line(exc), traceback.format_exc()
    except SystemExit as exc:  # a plugin calling sys.exit() must not end the worker or the bench
        seconds = time.perf_counter() - t0
        return "failed", None, seconds, f"SystemExit({exc.code!r})", traceback.format_exc()
    result, reason = _normalise_output(raw, image)
    if result is None:
        return "invalid_output", None, seconds, reason, ""
    return "ok", result, seconds, "", ""


def _read_only_view(image: np.ndarray) -> np.ndarray:
    """A fresh view of ``image`` over a read-only buffer: an in-process plugin cannot set
    ``writeable`` back on (numpy refuses for a read-only base), so it cannot change the frame the
    next extractor sees. Same contract as the worker, which gets a read-only copy."""
    view = np.asarray(memoryview(np.ascontiguousarray(image)).toreadonly())
    return view.view(image.dtype) if view.dtype != image.dtype else view


# --------------------------------------------------------------------------- message framing
# Pickle protocol 5 with out-of-band buffers: array payloads travel as raw bytes frames, so a
# 640x480 frame is not copied into the pickle stream. The child gets read-only arrays.


def _send(conn: mp_connection.Connection, obj: Any) -> None:
    buffers: list[pickle.PickleBuffer] = []
    payload = pickle.dumps(obj, protocol=5, buffer_callback=buffers.append)
    conn.send_bytes(struct.pack("<I", len(buffers)) + payload)
    for buf in buffers:
        conn.send_bytes(buf.raw())


def _recv_frames(conn: mp_connection.Connection) -> tuple[bytes, list[bytes]]:
    head = conn.recv_bytes()
    (n_buffers,) = struct.unpack_from("<I", head)
    return head, [conn.recv_bytes() for _ in range(n_buffers)]


def _loads(head: bytes, buffers: list[bytes]) -> Any:
    return pickle.loads(memoryview(head)[4:], buffers=buffers)


def _recv(conn: mp_connection.Connection) -> Any:
    return _loads(*_recv_frames(conn))


# --------------------------------------------------------------------------- worker (child side)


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
            with contextlib.suppress(OSError):
                os.killpg(0, signal.SIGKILL)  # the worker's session: it and the plugin's children
            os._exit(70)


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


def _worker_main(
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
        _send(
            conn,
            ("load_error", "failed", f"loading {name!r}: {_exception_line(exc)}", traceback.format_exc()),
        )
        return
    if memory_bytes is not None:
        import resource

        # Limit what a call may add on top of the loaded worker's footprint (Python, numpy, the
        # plugin's libraries and their address-space reservations differ between machines).
        limit = _vm_size_bytes() + memory_bytes
        with contextlib.suppress(ValueError, OSError):
            resource.setrlimit(resource.RLIMIT_AS, (limit, resource.getrlimit(resource.RLIMIT_AS)[1]))
    _send(conn, ("ready", os.getpid()))
    while True:
        try:
            frames = _recv_frames(conn)
        except (EOFError, OSError):
            return  # parent gone or closed the pipe
        try:
            request = _loads(*frames)
        except Exception as exc:  # e.g. a parameter whose class the worker cannot import
            _send(
                conn, ("done", "failed", None, math.nan, f"cannot read the call: {_exception_line(exc)}", "")
            )
            continue
        if request[0] == "stop":
            return
        _, image, roi, saturation_level, params = request
        sys.stdout.flush()
        status, result, seconds, message, log = _call_extractor(
            extractor, image, roi, saturation_level, params
        )
        sys.stdout.flush()
        sys.stderr.flush()
        try:
            _send(conn, ("done", status, result, seconds, message, log))
        except MemoryError:
            _send(conn, ("done", "oom", None, seconds, "MemoryError while sending the result", ""))
        except (EOFError, OSError):
            return


# --------------------------------------------------------------------------- parent side


def _default_loader(name: str) -> Extractor:
    from extractors import registry

    return registry.load(name)


def _default_trust(name: str) -> bool:
    from extractors import registry

    return registry.is_trusted(name)


def _is_unknown_name_error(exc: Exception) -> bool:
    try:
        from extractors.registry import UnknownExtractorError
    except ImportError:
        return False
    return isinstance(exc, UnknownExtractorError)


def _signal_name(number: int) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


class _Worker:
    """Parent-side handle of one persistent worker process."""

    def __init__(self, runner: ExtractorRunner, name: str):
        self.runner = runner
        self.name = name
        self.process = None
        self.conn: mp_connection.Connection | None = None
        self.killed_by_us = False
        self.log_fd: int | None = None
        self.log_path: str | None = None

    @property
    def alive(self) -> bool:
        return self.process is not None and self.process.is_alive()

    def start(self) -> None:
        """Launch the process (non-blocking; :meth:`wait_ready` collects the handshake)."""
        ctx = self.runner._ctx
        self._close_log()
        # A fresh log per worker process; the parent keeps it open and unlinks the name once the
        # child has opened it, so nothing is left in /tmp even if the parent is SIGKILLed later.
        self.log_fd, self.log_path = tempfile.mkstemp(prefix=f"laserbench-{_safe(self.name)}-", suffix=".log")
        parent_conn, child_conn = ctx.Pipe(duplex=True)
        self.process = ctx.Process(
            target=_worker_main,
            name=f"laserbench-worker-{self.name}",
            args=(
                child_conn,
                self.name,
                self.runner._loader,
                self.runner.memory_bytes,
                self.log_path,
                list(self.runner._child_sys_path),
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

        Only the last ``_LOG_TAIL_BYTES`` are read, so a plugin printing hundreds of MB costs the
        bench no memory; the file is then emptied (the worker appends, so it writes on from 0).
        """
        if self.log_fd is None:
            return ""
        try:
            size = os.fstat(self.log_fd).st_size
            if size == 0:
                return ""  # the common case: a quiet plugin
            start = max(0, size - _LOG_TAIL_BYTES)
            data = os.pread(self.log_fd, size - start, start)
            os.ftruncate(self.log_fd, 0)
        except OSError:
            return ""
        text = data.decode("utf-8", "replace")
        cut = start > 0 or len(text) > _LOG_TAIL_CHARS
        return "...\n" + text[-_LOG_TAIL_CHARS:] if cut else text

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
        _send(self.conn, ("extract", image, roi, saturation_level, dict(params or {})))

    def collect(self, deadline: float, t_submit: float) -> CallOutcome:
        reply = self._wait_reply(deadline)
        wall = time.perf_counter() - t_submit
        if isinstance(reply, CallOutcome):
            self.kill()
            return dataclasses.replace(reply, wall_seconds=wall)
        _, status, result, seconds, message, log = reply
        extra = self.read_log()
        log = "\n".join(part for part in (log, extra) if part)
        if status in HARD_STATUSES:
            self.kill()  # e.g. after MemoryError the interpreter state is suspect
        return CallOutcome(status, result, seconds, wall, message, log)

    def _wait_reply(self, deadline: float):
        """Next message from the worker, or a CallOutcome for timeout / death / broken pipe."""
        timeout = self.runner.timeout_s
        ready = mp_connection.wait(
            [self.conn, self.process.sentinel], max(0.0, deadline - time.perf_counter())
        )
        if self.conn in ready:
            try:
                return _recv(self.conn)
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
            self.killed_by_us = True
            self.process.kill()
        self.process.join(5.0)
        self._kill_group()
        with contextlib.suppress(Exception):
            self.conn.close()
        with contextlib.suppress(Exception):
            self.process.close()
        self.process = None
        self.conn = None

    def _kill_group(self) -> None:
        """SIGKILL what is left of the worker's process group (its session, see ``_worker_main``):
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
                _send(self.conn, ("stop",))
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


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)[:40]


_LIVE_RUNNERS: weakref.WeakSet[ExtractorRunner] = weakref.WeakSet()


@atexit.register
def _close_live_runners() -> None:
    for runner in list(_LIVE_RUNNERS):
        with contextlib.suppress(Exception):
            runner.close()


class ExtractorRunner:
    """Run extractors by name, untrusted ones in persistent, limited worker processes.

    Parameters
    ----------
    names : iterable of str
        Extractors to run (registry names). Unknown names raise from ``trust``/``loader``.
    isolate : bool, collection of str or None
        None: isolate exactly the untrusted plugins. True/False: isolate all/none. A collection
        of names: isolate those plus every untrusted plugin.
    timeout_s : float
        Per-call limit in s for isolated plugins (start-up and plugin import are not counted).
    memory_mb : float or None
        Address space in MiB a call may add to the worker's footprint after loading the plugin
        (``RLIMIT_AS`` = that footprint + ``memory_mb``); None for no limit.
    probe : bool
        Probe every isolated plugin on ``bench.model.line_frames.probe_frame`` at start-up and
        quarantine the ones that crash, hang or run out of memory.
    max_strikes : int
        Consecutive timeouts/ooms on real frames after which a plugin is quarantined (a crash
        quarantines at once).
    startup_timeout_s : float
        Limit in s for a worker to start and import its plugin.
    loader, trust : callable, optional
        ``loader(name) -> Extractor`` (must be picklable: a module-level function, it runs in the
        child) and ``trust(name) -> bool``; default ``extractors.registry.load`` / ``is_trusted``.
    child_sys_path : iterable of str
        Entries prepended to ``sys.path`` in each worker (e.g. a plugin fixture directory).

    Notes
    -----
    Isolated plugins are imported only inside their worker, never in the parent. Workers are
    daemonic, get SIGKILL when the parent dies (Linux), and are stopped by :meth:`close`, on
    context exit and at interpreter exit. Spawned workers re-import the parent's ``__main__``
    module (as ``__mp_main__``): a script that creates a runner needs an
    ``if __name__ == "__main__":`` guard, and the module behind the CLI entry point should import
    Mitsuba lazily so workers do not pay for it. One runner is not meant to be shared by threads.
    """

    def __init__(
        self,
        names: Iterable[str],
        *,
        isolate: bool | Collection[str] | None = None,
        timeout_s: float = 30.0,
        memory_mb: float | None = 2048,
        probe: bool = True,
        max_strikes: int = 3,
        startup_timeout_s: float = 60.0,
        loader: Callable[[str], Extractor] | None = None,
        trust: Callable[[str], bool] | None = None,
        child_sys_path: Iterable[str] = (),
    ):
        import multiprocessing

        names = list(dict.fromkeys(names))
        if not all(isinstance(n, str) and n for n in names):
            raise ValueError(f"names must be non-empty strings, got {names!r}")
        if not (isinstance(timeout_s, int | float) and timeout_s > 0):
            raise ValueError(f"timeout_s must be > 0, got {timeout_s!r}")
        if memory_mb is not None and not (isinstance(memory_mb, int | float) and memory_mb > 0):
            raise ValueError(f"memory_mb must be > 0 or None, got {memory_mb!r}")
        if not (isinstance(max_strikes, int) and max_strikes >= 1):
            raise ValueError(f"max_strikes must be an int >= 1, got {max_strikes!r}")
        self.names = tuple(names)
        self.timeout_s = float(timeout_s)
        self.memory_bytes = None if memory_mb is None else int(memory_mb * 2**20)
        self.max_strikes = max_strikes
        self.startup_timeout_s = float(startup_timeout_s)
        self._loader = loader or _default_loader
        trust = trust or _default_trust
        self._child_sys_path = tuple(str(p) for p in child_sys_path)
        self._ctx = multiprocessing.get_context("spawn")  # never fork: parent has LLVM threads
        self.quarantined: dict[str, CallOutcome] = {}
        self.probe_outcomes: dict[str, CallOutcome] = {}
        self._in_process: dict[str, Extractor] = {}
        self._workers: dict[str, _Worker] = {}
        self._strikes: dict[str, int] = {}
        self._closed = False

        isolated = {n for n in names if not trust(n)}
        if isolate is True:
            isolated = set(names)
        elif isolate is False:
            isolated = set()
        elif isinstance(isolate, Collection) and not isinstance(isolate, str):
            stray = set(isolate) - set(names)
            if stray:
                raise ValueError(f"isolate names {sorted(stray)} are not in names")
            isolated |= set(isolate)
        elif isolate is not None:
            raise ValueError(f"isolate must be None, a bool or a collection of names, got {isolate!r}")

        _LIVE_RUNNERS.add(self)
        try:
            for name in names:
                if name in isolated:
                    self._workers[name] = _Worker(self, name)
                else:
                    self._load_in_process(name)
            self._start_workers(list(self._workers))
            if probe:
                self._probe(list(self._workers))
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ public API

    def is_isolated(self, name: str) -> bool:
        self._check_name(name)
        return name in self._workers

    def worker_pid(self, name: str) -> int | None:
        """Process id of ``name``'s live worker; None when in-process or no worker is running."""
        self._check_name(name)
        worker = self._workers.get(name)
        return worker.process.pid if worker is not None and worker.alive else None

    def status(self, name: str) -> str:
        """``"quarantined"``, ``"in-process"``, ``"isolated"`` (worker alive) or ``"isolated-idle"``."""
        self._check_name(name)
        if name in self.quarantined:
            return "quarantined"
        if name in self._in_process:
            return "in-process"
        return "isolated" if self._workers[name].alive else "isolated-idle"

    def run(
        self,
        name: str,
        image: np.ndarray,
        *,
        roi: tuple[int, int] | None = None,
        saturation_level: float | None = None,
        params: Mapping[str, Any] | None = None,
    ) -> CallOutcome:
        """Run extractor ``name`` on one frame; plugin failures come back as the outcome.

        Parameters
        ----------
        name : str
            One of ``names``.
        image : (H, W) uint8, uint16 or float array
            Frame in counts; handed to the plugin read-only.
        roi : (row_min, row_max) or None
            Half-open search rows passed through to the extractor.
        saturation_level : float or None
            Clipping level in counts passed through.
        params : mapping or None
            Extractor keyword parameters.

        Raises
        ------
        ValueError
            Only for caller errors: unknown ``name``, a closed runner or an invalid ``image``.
        """
        self._check_name(name)
        if self._closed:
            raise ValueError("ExtractorRunner is closed")
        image = check_image(image)
        t0 = time.perf_counter()
        if name in self.quarantined:
            first = self.quarantined[name]
            return CallOutcome(
                first.status,
                None,
                math.nan,
                time.perf_counter() - t0,
                f"quarantined: {first.message}",
                "",
                quarantined=True,
            )
        if name in self._in_process:
            return self._run_in_process(name, image, roi, saturation_level, params, t0)
        return self._run_isolated(name, image, roi, saturation_level, params, t0)

    def close(self) -> None:
        """Stop every worker; idempotent."""
        self._closed = True
        for worker in self._workers.values():
            with contextlib.suppress(Exception):
                worker.stop()
        _LIVE_RUNNERS.discard(self)

    def __enter__(self) -> ExtractorRunner:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def __del__(self):
        with contextlib.suppress(Exception):
            self.close()

    # ------------------------------------------------------------------ internals

    def _check_name(self, name: str) -> None:
        if name not in self._workers and name not in self._in_process and name not in self.quarantined:
            raise ValueError(f"name {name!r} is not one of this runner's extractors {list(self.names)}")

    def _load_in_process(self, name: str) -> None:
        try:
            self._in_process[name] = self._loader(name)
        except Exception as exc:
            # A broken built-in must not stop the bench; unknown names are the caller's bug.
            if _is_unknown_name_error(exc):
                raise
            self.quarantined[name] = CallOutcome(
                "failed",
                None,
                math.nan,
                0.0,
                f"loading {name!r}: {_exception_line(exc)}",
                traceback.format_exc(),
            )

    def _start_workers(self, names: list[str]) -> None:
        """Spawn workers concurrently, then collect their handshakes."""
        for name in names:
            self._workers[name].start()
        deadline = time.perf_counter() + self.startup_timeout_s
        for name in names:
            failure = self._workers[name].wait_ready(deadline)
            if failure is not None:
                self.quarantined[name] = failure

    def _probe(self, names: list[str]) -> None:
        """Run the probe frame through all live workers in parallel; quarantine hard failures."""
        from bench.model import line_frames  # only when plugins are probed (scipy import)

        frame = line_frames.probe_frame()
        pending = []
        for name in names:
            if name in self.quarantined:
                continue
            try:
                self._workers[name].submit(frame, None, None, None)
            except (OSError, EOFError):
                pass  # died already: collect() classifies it
            pending.append((name, time.perf_counter()))
        deadline = time.perf_counter() + self.timeout_s
        while pending:
            # Collect in the order answers arrive so each wall time is that plugin's own.
            handles = {}
            for name, _ in pending:
                handles[self._workers[name].conn] = name
                handles[self._workers[name].process.sentinel] = name
            ready = mp_connection.wait(list(handles), max(0.0, deadline - time.perf_counter()))
            ready_names = {handles[h] for h in ready} if ready else {name for name, _ in pending}
            for name, t_submit in [p for p in pending if p[0] in ready_names]:
                outcome = self._workers[name].collect(deadline, t_submit)
                self.probe_outcomes[name] = outcome
                if outcome.status in QUARANTINE_ON_PROBE:
                    self.quarantined[name] = dataclasses.replace(outcome, message=f"probe: {outcome.message}")
            pending = [p for p in pending if p[0] not in ready_names]

    def _run_in_process(self, name, image, roi, saturation_level, params, t0) -> CallOutcome:
        view = _read_only_view(image)
        try:
            status, result, seconds, message, log = _call_extractor(
                self._in_process[name], view, roi, saturation_level, params or {}
            )
        except Exception as exc:  # KeyboardInterrupt belongs to the caller and propagates
            status, result, seconds, message, log = (
                "failed",
                None,
                math.nan,
                _exception_line(exc),
                traceback.format_exc(),
            )
        return CallOutcome(status, result, seconds, time.perf_counter() - t0, message, log)

    def _run_isolated(self, name, image, roi, saturation_level, params, t0) -> CallOutcome:
        worker = self._workers[name]
        if not worker.alive:
            worker.kill()
            worker.start()
            failure = worker.wait_ready(time.perf_counter() + self.startup_timeout_s)
            if failure is not None:
                self.quarantined[name] = failure
                return dataclasses.replace(failure, wall_seconds=time.perf_counter() - t0)
        t_submit = time.perf_counter()
        try:
            worker.submit(image, roi, saturation_level, params)
        except (pickle.PicklingError, TypeError, AttributeError) as exc:
            return CallOutcome(
                "failed",
                None,
                math.nan,
                time.perf_counter() - t0,
                f"cannot send the call: {_exception_line(exc)}",
            )
        except (OSError, EOFError):
            pass  # died between calls: collect() classifies it
        outcome = worker.collect(t_submit + self.timeout_s, t_submit)
        outcome = dataclasses.replace(outcome, wall_seconds=time.perf_counter() - t0)
        if outcome.status == "crashed":
            self.quarantined[name] = outcome
        elif outcome.status in HARD_STATUSES:
            self._strikes[name] = self._strikes.get(name, 0) + 1
            if self._strikes[name] >= self.max_strikes:
                self.quarantined[name] = dataclasses.replace(
                    outcome, message=f"{self._strikes[name]} in a row: {outcome.message}"
                )
        else:
            self._strikes[name] = 0
        return outcome
