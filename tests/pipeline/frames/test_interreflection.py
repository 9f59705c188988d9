"""The direct-lighting skip, measured: the interreflection probe and what scans do with it."""

from __future__ import annotations

import json
import textwrap

import numpy as np
import pytest

from bench.pipeline.frames import interreflection
from bench.render import radiance as render
from bench.render import scene
from tests.helpers.shared import build_once

BELT_ONLY = textwrap.dedent(
    '''
    """The profile target's belt alone (a flat matte plane cannot light itself), declaring
    three bounces it does not need."""
    import sys

    sys.path.insert(0, {scenes!r})
    import profile_target

    DEFAULTS = dict(profile_target.DEFAULTS)


    def scene(**params):
        d = profile_target.scene(**params)
        for name in ("prism", "bump"):
            d.pop(name)
        d["integrator"]["max_depth"] = 3
        return d
    '''
)


@pytest.fixture(scope="module")
def belt_only(variant, tmp_path_factory):
    from tests.helpers.paths import SCENES

    path = tmp_path_factory.mktemp("scenes") / "belt_only.py"
    path.write_text(BELT_ONLY.format(scenes=str(SCENES)))
    return scene.resolve(str(path))


def test_a_flat_belt_needs_no_bounces_and_dropping_them_changes_no_pixel(belt_only):
    import mitsuba as mi

    loaded = scene.load(belt_only)
    assert loaded.max_depth == 3
    found = interreflection.measure(loaded)
    assert found["compared"] == [1, 3]
    assert found["max_counts"] == 0.0 and found["pixels_over"] == 0
    assert found["negligible"] and found["depth"] == 1
    # The skip is exact: the same seed gives the same laser and ambient light at depth 1 and 3.
    frames = [
        np.array(
            mi.render(
                loaded.scene,
                integrator=mi.load_dict({"type": "laser_split", "max_depth": depth}),
                spp=8,
                seed=render._opaque_seed(2),
            )
        )
        for depth in (1, 3)
    ]
    assert frames[0][..., -2].max() > 0
    np.testing.assert_array_equal(frames[0], frames[1])


@pytest.fixture(scope="module")
def profile_probe(variant, tmp_path_factory):
    """``(source, loaded, measure(loaded))`` of profile_target: one probe (two full-frame renders)
    per test run (whichever xdist worker asks first), shared by the tests that read it."""
    source = scene.resolve("profile_target")
    loaded = scene.load(source)
    measured = build_once(tmp_path_factory, "probe-profile_target", lambda _: interreflection.measure(loaded))
    return source, loaded, measured


def test_the_glossy_prism_reflects_the_line_that_direct_lighting_leaves_out(profile_probe):
    _, _, found = profile_probe
    assert found["declared_depth"] == 1 and found["compared"] == [1, interreflection.PROBE_DEPTH]
    assert found["max_counts"] > 5 and found["pixels_over"] > 100
    assert not found["negligible"] and found["depth"] == 1  # the declaration stands, with a warning


@pytest.fixture(scope="module")
def ghost_probe(variant, tmp_path_factory):
    """``measure()`` of ghost_corner, taken once per test run (two full-frame renders)."""

    def build(_folder):
        return interreflection.measure(scene.load(scene.resolve("ghost_corner")))

    return build_once(tmp_path_factory, "probe-ghost_corner", build)


def test_the_ghost_corner_keeps_its_second_bounce(ghost_probe):
    found = ghost_probe
    assert found["compared"] == [1, 2]
    assert found["max_counts"] > 20 and found["depth"] == 2


def test_probe_results_are_cached_and_a_damaged_entry_is_measured_again(profile_probe, tmp_path, monkeypatch):
    source, loaded, measured = profile_probe
    calls = []

    def counting(loaded):  # the real measurement of this scene, taken once for the module
        calls.append(1)
        return json.loads(json.dumps(measured))  # a fresh copy each call, as measure() returns

    monkeypatch.setattr(interreflection, "measure", counting)
    first = interreflection.probe(loaded, source, cache_root=tmp_path)
    assert first == measured
    assert interreflection.probe(loaded, source, cache_root=tmp_path) == first
    assert len(calls) == 1
    (entry,) = (tmp_path / "probes").glob("*.json")
    entry.write_text("{broken")
    assert interreflection.probe(loaded, source, cache_root=tmp_path) == first
    assert len(calls) == 2
    assert json.loads(entry.read_text()) == first


def test_a_scan_drops_bounces_the_probe_finds_empty(ghost_probe, tmp_path, monkeypatch):
    """ghost_corner declares 2 bounces, so it scans the full frame; told by the probe that they
    add nothing, the scan renders direct light in the laser band instead."""
    from bench.pipeline.jobs.scan import run_scan

    source = scene.resolve("ghost_corner")
    # The scan's probe measures what ghost_probe measured (same scene, same probe renders).
    monkeypatch.setattr(interreflection, "measure", lambda loaded: dict(ghost_probe))
    kept = run_scan(source, frames=1, step_mm=5.0, extractor="cog", spp=4, cache_root=tmp_path / "a")
    assert kept.scores["interreflection"]["depth"] == 2
    assert kept.timings["band_rows"] == [0, 480]

    def empty(loaded, source, **kw):
        return {
            "declared_depth": 2,
            "compared": [1, 2],
            "max_counts": 0.0,
            "pixels_over": 0,
            "negligible": True,
            "depth": 1,
        }

    monkeypatch.setattr(interreflection, "probe", empty)
    dropped = run_scan(source, frames=1, step_mm=5.0, extractor="cog", spp=4, cache_root=tmp_path / "b")
    rows = dropped.timings["band_rows"]
    assert rows[1] - rows[0] < 0.3 * 480


def test_the_scan_cli_warns_about_light_the_scene_leaves_out(profile_probe, tmp_path, monkeypatch):
    from tests.helpers.cli import laserbench_inprocess

    # The probe of profile_target is measured once for the module (the command runs in this
    # process); what is tested here is what the scan command does with it.
    _, _, measured = profile_probe
    scanned = []
    monkeypatch.setattr(interreflection, "measure", lambda loaded: scanned.append(1) or dict(measured))
    rc, _, err = laserbench_inprocess(
        "scan",
        "profile_target",
        "--frames",
        "1",
        "--spp",
        "4",
        "--out",
        tmp_path / "s",
        "--cache",
        tmp_path / "c",
    )
    assert rc == 0, err
    warning = [line for line in err.splitlines() if line.startswith("warning:")]
    assert len(warning) == 1 and "max_depth 1" in warning[0] and "interreflected" in warning[0]
    scores = json.loads((tmp_path / "s" / "scan_scores.json").read_text())
    assert scores["interreflection"]["negligible"] is False
    assert scanned == [1]  # the scan probed the scene (a cold cache)


def test_the_probe_traces_the_laser_alone_and_gets_the_full_integrators_laser(variant):
    """The probe's renders leave the ambient term out; their laser AOV is the full integrator's,
    bit for bit (the ambient's samples come after each bounce's laser sample). 2 spp keeps it
    quick."""
    import mitsuba as mi

    loaded = scene.load(scene.resolve("profile_target"), spp=2)
    for depth in (1, 3):
        full = mi.load_dict({"type": "laser_split", "max_depth": depth})
        alone = mi.load_dict({"type": "laser_split", "max_depth": depth, "ambient": False})
        seed = render._opaque_seed(3)
        a = np.array(mi.render(loaded.scene, integrator=full, spp=2, seed=seed))[..., -2]
        b = np.array(mi.render(loaded.scene, integrator=alone, spp=2, seed=seed))[..., -2]
        assert a.max() > 0
        np.testing.assert_array_equal(a, b)
