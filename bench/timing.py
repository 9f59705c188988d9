"""The one timing loop: how long repeated calls take, and their median.

Every timed figure of the bench goes through :func:`sample_seconds` (``laserbench perf``'s
throughput, growth and render timings, ``laserbench perf extractors``, and the main job's
``ms_per_frame`` through :func:`bench.pipeline.jobs.suite.extract_and_time`), so they all time the
same thing: the call itself, on :func:`time.perf_counter`, or the time the call reports of itself.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable, Iterable
from typing import Any, TypeVar

__all__ = ["median_ms", "paired_samples", "sample_seconds"]

T = TypeVar("T")


def sample_seconds(
    call: Callable[[], T],
    repeats: int,
    *,
    seconds: Callable[[T], float] | None = None,
    ok: Callable[[T], Any] | None = None,
) -> list[float]:
    """Durations of up to ``repeats`` calls of ``call``, s.

    Parameters
    ----------
    call : callable()
        The work to time (warm it up first: the first call of an extractor pays imports and caches).
    repeats : int
        Calls to make (0 gives an empty list).
    seconds : callable(result) -> float, optional
        The duration a call reports of itself (e.g. a worker's own clock, which leaves out the
        time the result spends in transit); default: wall time around the call.
    ok : callable(result) -> bool, optional
        When it is false for a call's result the loop stops, that call not counted (a crashed
        extractor is not timed again).

    Returns
    -------
    list of float
        One duration per counted call, s, in call order.
    """
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = call()
        wall = time.perf_counter() - t0
        if ok is not None and not ok(result):
            break
        out.append(float(seconds(result)) if seconds is not None else wall)
    return out


def paired_samples(
    call: Callable[[], Any], reference: Callable[[], Any], repeats: int, *, references_per_call: int = 4
) -> tuple[list[float], list[float]]:
    """Durations of ``repeats`` calls of ``call``, each right after ``references_per_call`` calls
    of ``reference``, s: ``(call's, reference's)``.

    Alternated, the two see the same machine: on a shared host whose speed drifts while a
    benchmark runs (±20 % from minute to minute here), a reference timed in one block and the
    call in a later one gave their ratio that drift; timed in turn, both slow down alike.
    """
    calls: list[float] = []
    references: list[float] = []
    for _ in range(repeats):
        references.extend(sample_seconds(reference, references_per_call))
        calls.extend(sample_seconds(call, 1))
    return calls, references


def median_ms(samples_s: Iterable[float]) -> float:
    """Median of the finite durations, ms (NaN when there is none)."""
    finite = [t for t in samples_s if math.isfinite(t)]
    return 1e3 * statistics.median(finite) if finite else math.nan
