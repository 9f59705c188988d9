"""The efficiency table is what the extractors measure on synthetic frames with exact truth."""

from __future__ import annotations

import pytest

from bench.metrics import efficiency


@pytest.mark.parametrize("name", sorted(efficiency.EFFICIENCY))
def test_table_matches_the_measured_efficiency(name):
    from extractors import registry

    ex = registry.load(name)
    measured = efficiency.measure(lambda frame: ex.extract(frame, saturation_level=255))["max"]
    # Rounded up to 0.01 in the table: never below the measurement, and not far above it.
    assert measured <= efficiency.EFFICIENCY[name] + 1e-9
    assert efficiency.EFFICIENCY[name] <= measured * 1.05 + 0.02


def test_unknown_extractor_has_no_efficiency():
    assert efficiency.efficiency("my_plugin") != efficiency.efficiency("my_plugin")  # NaN
    assert efficiency.efficiency("gaussian:half_width=3") == efficiency.EFFICIENCY["gaussian"]
