"""Shared fixtures: a Mitsuba variant with the bench's plugins, and scene helpers.

Mitsuba-style: the variant is set once per session (plugins registered for it); Dr.Jit's state
is flushed between rendering tests so one test's kernels and buffers don't leak into the next.
"""

from __future__ import annotations

import json
import sys

import pytest

from tests.helpers.paths import ROOT

SCENES = ROOT / "scenes"


@pytest.fixture(scope="session")
def variant():
    """Set the default CPU variant (probing the backend first) and register the plugins."""
    from bench.render.mitsuba_env import DEFAULT_CPU_VARIANT, ensure_variant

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


@pytest.fixture(scope="module")
def shared_probe(tmp_path_factory):
    """The interreflection probe measured once per test run and scene, for tests that scan but
    do not test the probe (its own tests, tests/pipeline/frames/test_interreflection.py, measure).

    Every ``run_scan`` with a fresh cache root measures the probe again (two full-frame renders).
    Here ``probe`` first runs for real against a cache folder the whole run shares (any xdist
    worker; keyed by the probe's own cache key, so another scene, variant, override or input file
    is measured anew), then runs for real against the caller's cache root with that measurement:
    the caller's cache gets the same entry, read and written by the same code. A test that
    replaces ``measure`` itself gets its replacement, unshared.
    """
    from bench.pipeline.frames import interreflection
    from tests.helpers.shared import run_folder

    store = run_folder(tmp_path_factory) / "probe-cache"
    real_probe, real_measure = interreflection.probe, interreflection.measure

    def probe(loaded, source, *, variant=None, cache_root=None):
        if interreflection.measure is not real_measure:
            return real_probe(loaded, source, variant=variant, cache_root=cache_root)
        found = real_probe(loaded, source, variant=variant, cache_root=store)
        if found is None:  # not a laser_split scene
            return None
        interreflection.measure = lambda _loaded: json.loads(json.dumps(found))  # a fresh copy
        try:
            return real_probe(loaded, source, variant=variant, cache_root=cache_root)
        finally:
            interreflection.measure = real_measure

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(interreflection, "probe", probe)
        yield


# --------------------------------------------------------------------------- Hypothesis profiles
# ``ci``: deterministic (derandomize) and modest, for the default run; ``stress``: many more
# examples, used by the ``@pytest.mark.stress`` property tests explicitly. ``HYPOTHESIS_PROFILE``
# selects the profile of the tests that do not name one (default ``ci``).
import os as _os  # noqa: E402

from hypothesis import settings as _hyp_settings  # noqa: E402

_hyp_settings.register_profile("ci", derandomize=True, max_examples=20, deadline=None, database=None)
_hyp_settings.register_profile("stress", max_examples=300, deadline=None)
_hyp_settings.load_profile(_os.environ.get("HYPOTHESIS_PROFILE", "ci"))


def pytest_configure(config):
    """Under pytest-xdist, each worker renders with its share of the cores: N workers with
    Dr.Jit's default pool (one thread per core) would each take every core and oversubscribe them."""
    workers = int(_os.environ.get("PYTEST_XDIST_WORKER_COUNT", "0") or 0)
    if workers > 1:
        import drjit

        drjit.set_thread_count(max(1, (_os.cpu_count() or 1) // workers))
