"""Shared fixtures: a Mitsuba variant with the bench's plugins, and scene helpers.

Mitsuba-style: the variant is set once per session (plugins registered for it); Dr.Jit's state
is flushed between rendering tests so one test's kernels and buffers don't leak into the next.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCENES = ROOT / "scenes"


@pytest.fixture(scope="session")
def variant():
    """Set the default CPU variant (probing the backend first) and register the plugins."""
    from bench.mitsuba_env import DEFAULT_CPU_VARIANT, ensure_variant

    return ensure_variant(DEFAULT_CPU_VARIANT)


@pytest.fixture
def mi(variant):
    """The ``mitsuba`` module with the variant set; Dr.Jit caches flushed afterwards."""
    import drjit as dr
    import mitsuba

    yield mitsuba
    dr.sync_thread()
    dr.flush_malloc_cache()


@pytest.fixture(scope="session")
def profile_module():
    """``scenes/profile_target.py`` as a module (geometry helpers, DEFAULTS, scene())."""
    sys.path.insert(0, str(SCENES))
    import profile_target

    return profile_target
