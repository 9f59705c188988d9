"""bench.timing against an independent stopwatch and workloads of known duration."""

from __future__ import annotations

import math
import time

import pytest

from bench.timing import median_ms, paired_samples, sample_seconds


def test_wall_samples_time_each_call_and_fit_inside_a_stopwatch():
    t0 = time.perf_counter()
    samples = sample_seconds(lambda: time.sleep(0.005), 4)
    stopwatch = time.perf_counter() - t0
    assert len(samples) == 4
    assert all(0.005 <= s < 0.005 + 0.05 for s in samples)  # sleep never returns early
    assert sum(samples) <= stopwatch
    assert sample_seconds(lambda: None, 0) == []


def test_reported_seconds_and_stopping_on_a_failed_call():
    results = iter([(True, 0.25), (True, 0.5), (False, 9.0), (True, 1.0)])
    calls = []

    def call():
        calls.append(1)
        return next(results)

    got = sample_seconds(call, 4, seconds=lambda r: r[1], ok=lambda r: r[0])
    assert got == [0.25, 0.5]  # the failed call is not counted and nothing runs after it
    assert len(calls) == 3


def test_median_ms_skips_non_finite_samples():
    assert median_ms([0.001, math.nan, 0.003, math.inf, 0.002]) == pytest.approx(2.0)
    assert median_ms([0.001, 0.002]) == pytest.approx(1.5)
    assert math.isnan(median_ms([math.nan]))
    assert math.isnan(median_ms([]))


def test_paired_samples_alternate_the_reference_and_the_call():
    order = []

    def call():
        order.append("c")
        time.sleep(0.002)

    def reference():
        order.append("r")

    calls, refs = paired_samples(call, reference, 3, references_per_call=2)
    assert order == ["r", "r", "c"] * 3  # each call right after its references
    assert len(calls) == 3 and len(refs) == 6
    assert min(calls) >= 0.002 > max(refs)
