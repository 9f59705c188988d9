"""Crash-isolated execution of extractor plugins.

Third-party extractors are untrusted code: they may segfault, abort, hang, exhaust memory or
return garbage. :class:`ExtractorRunner` runs each untrusted plugin in its own persistent worker
process (multiprocessing *spawn* context: the parent has Dr.Jit/LLVM threads, which ``fork``
would copy in an undefined state), with a per-call timeout and an address-space limit, and turns
every way a call can end into one :class:`~bench.pipeline.isolation.outcomes.CallOutcome` (the
statuses are listed in :mod:`bench.pipeline.isolation.outcomes`).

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

The pieces: :mod:`~bench.pipeline.isolation.outcomes` (statuses, the call and its classification),
:mod:`~bench.pipeline.isolation.framing` (the wire format), :mod:`~bench.pipeline.isolation.worker`
(the child process), :mod:`~bench.pipeline.isolation.handle` (the parent's handle of one worker)
and this module (the policy across calls and extractors).
"""

from __future__ import annotations

import atexit
import contextlib
import dataclasses
import math
import pickle
import time
import traceback
import weakref
from collections.abc import Callable, Collection, Iterable, Mapping
from multiprocessing import connection as mp_connection
from typing import Any

import numpy as np

from bench.pipeline.isolation import DEFAULT_MEMORY_MB, DEFAULT_TIMEOUT_S
from bench.pipeline.isolation.handle import WorkerHandle
from bench.pipeline.isolation.outcomes import (
    HARD_STATUSES,
    QUARANTINE_ON_PROBE,
    STATUSES,
    CallOutcome,
    call_extractor,
    exception_line,
)
from extractors.base import Extractor, check_image

# The outcome types are imported from here by most callers (re-exported).
__all__ = ["HARD_STATUSES", "QUARANTINE_ON_PROBE", "STATUSES", "CallOutcome", "ExtractorRunner"]


def _read_only_view(image: np.ndarray) -> np.ndarray:
    """A fresh view of ``image`` over a read-only buffer: an in-process plugin cannot set
    ``writeable`` back on (numpy refuses for a read-only base), so it cannot change the frame the
    next extractor sees. Same contract as the worker, which gets a read-only copy."""
    view = np.asarray(memoryview(np.ascontiguousarray(image)).toreadonly())
    return view.view(image.dtype) if view.dtype != image.dtype else view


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
        timeout_s: float = DEFAULT_TIMEOUT_S,
        memory_mb: float | None = DEFAULT_MEMORY_MB,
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
        self._workers: dict[str, WorkerHandle] = {}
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
                    self._workers[name] = WorkerHandle(
                        name,
                        loader=self._loader,
                        memory_bytes=self.memory_bytes,
                        timeout_s=self.timeout_s,
                        child_sys_path=self._child_sys_path,
                        ctx=self._ctx,
                    )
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
                f"loading {name!r}: {exception_line(exc)}",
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
            status, result, seconds, message, log = call_extractor(
                self._in_process[name], view, roi, saturation_level, params or {}
            )
        except Exception as exc:  # KeyboardInterrupt belongs to the caller and propagates
            status, result, seconds, message, log = (
                "failed",
                None,
                math.nan,
                exception_line(exc),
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
                f"cannot send the call: {exception_line(exc)}",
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
