"""The jobs' tests scan without testing the interreflection probe: it is measured once per run."""

import pytest


@pytest.fixture(scope="module", autouse=True)
def _probe_measured_once(shared_probe):
    """See ``shared_probe`` in tests/conftest.py."""
