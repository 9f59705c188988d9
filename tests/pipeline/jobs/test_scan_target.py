"""scan_target: parts that enter and leave the sheet; their tops read from the range image."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from tests.helpers.paths import SCENES


def test_parts_are_finite_watertight_and_shorter_than_the_travel():
    sys.path.insert(0, str(SCENES))
    import scan_target

    meshes = scan_target.meshes()
    travel = 200 * 0.5  # the default scan
    for name, mesh in meshes.items():
        assert mesh.is_watertight or name == "pocket", name
        if name != "belt":
            assert mesh.extents[1] < travel and mesh.bounds[0, 2] == pytest.approx(0.0, abs=1e-9), name
    assert meshes["prism"].bounds[1, 2] == pytest.approx(30.0)
    assert meshes["dome"].bounds[1, 2] == pytest.approx(30.0)
    assert meshes["step"].bounds[1, 2] == pytest.approx(20.0)


@pytest.mark.slow  # 36 frames of scan_target at 16 spp (~8-11 s); acceptance/parts scans it too
def test_dome_and_prism_tops_from_the_range_image(variant, tmp_path):
    """A short scan over the dome's apex and the prism's ridge reads both tops within 0.1 mm of
    30 mm from the range image; every measured point lies near the moved meshes. At the scene's
    16 spp (at 4 spp the ambient light's Monte Carlo noise in the laser shadows beside the dome
    reads as lines 35 mm high, and the dome's 5 x 5 median top with them)."""
    from bench.pipeline.jobs.scan import run_scan
    from bench.render import scene

    # Object-frame y seen by the sheet is -shift: 8 .. -9.5 mm covers the dome's apex (y = 0) and
    # the prism's full-height ridge (y <= -5).
    r = run_scan(
        scene.resolve("scan_target"),
        frames=36,
        step_mm=0.5,
        start_mm=-8.0,
        extractor="gaussian",
        cache_root=tmp_path,
    )
    tops = r.scores["objects"]
    assert abs(tops["dome"]["top_mm"] - 30.0) <= 0.1, tops["dome"]
    assert abs(tops["prism"]["top_mm"] - 30.0) <= 0.1, tops["prism"]
    assert r.scores["cloud_to_mesh_mm"]["mean"] <= 0.2
    assert sum(r.scores["truth_states"].values()) == 36 * 640
    assert r.states is not None and r.states.shape == (36, 640)
    # Outside edge pixels (state 0) the truth heights are exactly the truth-valid pixels.
    assert np.isfinite(r.truth[r.states != 0]).sum() == r.scores["truth_valid"]
    assert (r.states == 0).sum() == r.scores["edge_pixels"]
