"""How one extractor call ends: the statuses, :class:`CallOutcome`, and the call itself.

Every way a call can end is one status:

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

:func:`call_extractor` makes one call and classifies what the plugin did (``ok``, ``failed``,
``oom`` on MemoryError, ``invalid_output``); it runs in a worker and, for trusted built-ins, in the
bench's own process. The statuses only the parent can see (``crashed``, ``timeout``) come from the
worker handle (:mod:`bench.pipeline.isolation.handle`).
"""

from __future__ import annotations

import dataclasses
import time
import traceback
from collections.abc import Mapping
from typing import Any

import numpy as np

from extractors.base import Extractor, FunctionExtractor, LineResult

__all__ = [
    "HARD_STATUSES",
    "QUARANTINE_ON_PROBE",
    "STATUSES",
    "CallOutcome",
    "call_extractor",
    "exception_line",
    "normalise_output",
    "short_line",
]

#: Every way a call can end (see above), ``ok`` first.
STATUSES = ("ok", "failed", "crashed", "timeout", "oom", "invalid_output")
#: Statuses after which the worker process is no longer trusted and is respawned.
HARD_STATUSES = frozenset({"crashed", "timeout", "oom"})
#: Probe statuses that quarantine a plugin for the rest of the run.
QUARANTINE_ON_PROBE = frozenset({"crashed", "timeout", "oom"})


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


def short_line(text: str, limit: int = 300) -> str:
    """``text`` on one line, whitespace collapsed, cut to ``limit`` characters (an outcome's message)."""
    line = " ".join(str(text).split())
    return line if len(line) <= limit else line[: limit - 3] + "..."


def exception_line(exc: BaseException) -> str:
    """``Type: message`` of an exception, on one short line."""
    return short_line(f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__)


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


def normalise_output(raw: Any, image: np.ndarray) -> tuple[LineResult | None, str]:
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
            return None, exception_line(exc)
        return LineResult(**fields), ""
    if raw is None or isinstance(raw, str | bytes | Mapping):
        return None, f"returned {type(raw).__name__}, expected LineResult or (W,) rows array"
    try:
        rows = np.asarray(raw)
    except Exception as exc:  # arbitrary objects may fail to convert in arbitrary ways
        return None, f"returned {type(raw).__name__} not convertible to an array ({exception_line(exc)})"
    if rows.shape != (width,):
        return None, f"returned rows of shape {rows.shape}, expected ({width},)"
    if not (np.issubdtype(rows.dtype, np.floating) or np.issubdtype(rows.dtype, np.integer)):
        return None, f"returned rows of dtype {rows.dtype}, expected float"
    return LineResult.from_rows(rows.astype(np.float64), image), ""


def call_extractor(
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
        return "oom", None, seconds, f"MemoryError: {short_line(str(exc)) or 'out of memory'}", ""
    except Exception as exc:
        seconds = time.perf_counter() - t0
        return "failed", None, seconds, exception_line(exc), traceback.format_exc()
    except SystemExit as exc:  # a plugin calling sys.exit() must not end the worker or the bench
        seconds = time.perf_counter() - t0
        return "failed", None, seconds, f"SystemExit({exc.code!r})", traceback.format_exc()
    result, reason = normalise_output(raw, image)
    if result is None:
        return "invalid_output", None, seconds, reason, ""
    return "ok", result, seconds, "", ""
