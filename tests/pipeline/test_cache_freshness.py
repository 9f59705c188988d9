"""Cached results are never stale: every key comes from what actually runs.

- the scene key covers every file the scene reads (a mesh a Python scene opens, a helper module it
  imports, an XML include) and nothing else (an unrelated ``.py`` beside it, an editor lock file);
- the render key covers whole layers (a plugin, ``scene_parts``, a module added tomorrow);
- the report digest covers every module the report can import;
- a built-in extractor's result key covers its own module and the shared machinery it imports.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from bench.pipeline.frames import cached_frames
from bench.render import scene as scenes
from bench.render import scene_inputs
from tests.helpers.paths import ROOT

USER_SCENE = '''
"""A user's part read from parts/part.stl with trimesh, on a belt, under a vertical sheet."""
import math
from pathlib import Path

import numpy as np
import trimesh

from partlib import belt_size

from bench.render.scene_parts import mitsuba_mesh

HERE = Path(__file__).resolve().parent
DEFAULTS = {"spp": 1, "seed": 0}


def scene(**params):
    import mitsuba as mi

    p = {**DEFAULTS, **params}
    view = math.radians(12.0)
    eye = [0.0, -505.0 * math.sin(view), 505.0 * math.cos(view)]
    cam = mi.ScalarTransform4f().look_at(origin=eye, target=[0.0, 0.0, 0.0], up=[0.0, 0.0, 1.0])
    laser = np.array([[-1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, -1.0, 450.0], [0, 0, 0, 1.0]])
    belt = trimesh.creation.box(extents=(belt_size(), belt_size(), 10.0))
    belt.apply_translation((0.0, 0.0, -5.0))
    part = trimesh.load(HERE / "parts" / "part.stl")
    return {
        "type": "scene",
        "integrator": {"type": "laser_split", "max_depth": 1},
        "sensor": {
            "type": "scheimpflug", "to_world": cam, "focal_length": 8.0, "f_number": 8.0,
            "focus_distance": 505.0, "tilt": 0.0, "pixel_pitch": 24.0, "exposure_time_us": 1000.0,
            "film": {"type": "hdrfilm", "width": 160, "height": 120, "pixel_format": "luminance",
                     "rfilter": {"type": "box"}},
            "sampler": {"type": "independent", "sample_count": int(p["spp"]), "seed": int(p["seed"])},
        },
        "laser": {"type": "laser_sheet", "to_world": mi.ScalarTransform4d(laser), "power": 0.01,
                  "fan_angle": 60.0, "waist": 1.2, "waist_distance": 450.0, "wavelength": 660.0},
        "ambient": {"type": "constant", "radiance": {"type": "spectrum", "value": 5e-7}},
        "belt": mitsuba_mesh("belt", belt, {"type": "diffuse"}),
        "part": mitsuba_mesh("part", part, {"type": "diffuse"}),
    }
'''


def _write_part(folder: Path, height: float) -> None:
    import trimesh

    box = trimesh.creation.box(extents=(60.0, 60.0, height))
    box.apply_translation((0.0, 0.0, height / 2))
    box.export(folder / "part.stl")


@pytest.fixture
def user_scene(tmp_path):
    folder = tmp_path / "user"
    (folder / "parts").mkdir(parents=True)
    (folder / "userpart.py").write_text(USER_SCENE)
    (folder / "partlib.py").write_text("def belt_size():\n    return 400.0\n")
    _write_part(folder / "parts", 25.0)
    return folder


def _part_height(frame) -> float:
    import numpy as np

    t = frame.truth
    h = t.height_mm[(t.state == "valid") & (t.height_mm > 15)]
    return float(np.median(h)) if h.size else float("nan")


def test_a_python_scene_is_keyed_by_the_mesh_it_opens_and_the_module_it_imports(user_scene, tmp_path):
    source = scenes.resolve(user_scene / "userpart.py")
    cache = tmp_path / "cache"

    frame, key1, hit = cached_frames.scene_frame(source, root=cache)
    assert (hit, frame.meta["cache"]) == (False, "miss")
    assert abs(_part_height(frame) - 25.0) < 0.2
    inputs = frame.meta["inputs"]
    assert {"userpart.py", "parts/part.stl", "partlib.py"} <= set(inputs)
    assert not any(os.path.isabs(p) for p in inputs)

    frame, key2, hit = cached_frames.scene_frame(source, root=cache)
    assert (hit, frame.meta["cache"], key2) == (True, "hit", key1)

    # An unrelated module and an editor's dangling lock file beside the scene change nothing.
    (user_scene / "unrelated.py").write_text("X = 1\n")
    os.symlink("root@host.1234:1700000000", user_scene / ".#userpart.py")
    frame, _, hit = cached_frames.scene_frame(source, root=cache)
    assert hit

    # Editing the mesh the scene opens is a miss, and the truth follows the new part.
    _write_part(user_scene / "parts", 35.0)
    frame, key3, hit = cached_frames.scene_frame(source, root=cache)
    assert not hit and key3 != key1
    assert abs(_part_height(frame) - 35.0) < 0.2

    # So is editing a helper module the scene imports (already imported in this process).
    (user_scene / "partlib.py").write_text("def belt_size():\n    return 420.0\n")
    frame, _, hit = cached_frames.scene_frame(source, root=cache)
    assert not hit


def test_an_xml_scene_covers_its_includes_and_meshes_only(tmp_path):
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "part.ply").write_bytes(b"ply\n")
    (tmp_path / "inc.xml").write_text(
        '<scene version="3.0.0"><shape type="ply"><string name="filename" value="meshes/part.ply"/>'
        "</shape></scene>"
    )
    (tmp_path / "main.xml").write_text('<scene version="3.0.0"><include filename="inc.xml"/></scene>')
    (tmp_path / "other.xml").write_text("<scene/>")
    found = scene_inputs.manifest(tmp_path / "main.xml", scene_inputs.xml_files(tmp_path / "main.xml"))
    assert sorted(found) == ["inc.xml", "main.xml", "meshes/part.ply"]
    assert scene_inputs.manifest_is_current(tmp_path / "main.xml", found)
    (tmp_path / "meshes" / "part.ply").write_bytes(b"ply\nedited\n")
    assert not scene_inputs.manifest_is_current(tmp_path / "main.xml", found)


def test_a_stale_entry_is_discarded_and_rebuilt(tmp_path):
    """obtain(): a cached frame whose recorded input changed is rebuilt, never served."""
    from bench.pipeline.frames.frame import produce_frame

    scene_file = tmp_path / "scene.py"
    scene_file.write_text("# v1\n")
    frame = produce_frame(scenes.resolve("textbook_profile"), seed=0)
    frame.meta["inputs"] = scene_inputs.manifest(scene_file, [])
    built = []

    def build():
        built.append(1)
        return frame

    key = "a" * 64
    for _ in range(2):
        got, content, hit = cached_frames.obtain(scene_file, key, build, root=tmp_path / "c")
    assert (len(built), hit) == (1, True)
    scene_file.write_text("# v2\n")
    frame.meta["inputs"] = scene_inputs.manifest(scene_file, [])
    got, content2, hit = cached_frames.obtain(scene_file, key, build, root=tmp_path / "c")
    assert (len(built), hit) == (2, False) and content2 != content


def _copy_of_the_code(tmp_path: Path) -> Path:
    copy = tmp_path / "code"
    for name in ("bench", "extractors", "scenes"):
        shutil.copytree(ROOT / name, copy / name, ignore=shutil.ignore_patterns("__pycache__"))
    return copy


def _in_copy(copy: Path, code: str) -> str:
    env = {**os.environ, "PYTHONPATH": str(copy)}
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        env=env,
        check=True,
        cwd=copy,
    )
    return out.stdout.strip()


RENDER_HASH = "from bench.pipeline.frames.frame import render_code_hash; print(render_code_hash())"
REPORT_FILES = "from bench.reporting.freshness import report_code_files; print(len(report_code_files()))"
EXTRACTOR_HASHES = """
import json
from bench.pipeline.isolation.result_cache import extractor_code_hash
print(json.dumps({n: extractor_code_hash(n) for n in ("cog", "gaussian", "robust")}))
"""


def test_render_key_covers_whole_layers_and_new_modules(tmp_path):
    copy = _copy_of_the_code(tmp_path)
    assert _in_copy(copy, "import bench; print(bench.__file__)").startswith(str(copy))
    seen = {_in_copy(copy, RENDER_HASH)}
    for edited in (
        "bench/render/plugins/laser_subsurface.py",
        "bench/render/scene_parts.py",
        "bench/model/sensor.py",
    ):
        with open(copy / edited, "a") as f:
            f.write("\n# edited\n")
        seen.add(_in_copy(copy, RENDER_HASH))
    (copy / "bench" / "render" / "new_stage.py").write_text('"""A module added later."""\n')
    seen.add(_in_copy(copy, RENDER_HASH))
    assert len(seen) == 5  # every edit, and the new module, changed the key
    # The reporting layer is not render code.
    with open(copy / "bench" / "reporting" / "figures.py", "a") as f:
        f.write("\n# edited\n")
    assert _in_copy(copy, RENDER_HASH) in seen


def test_report_digest_covers_the_modules_the_report_imports(tmp_path):
    from bench.reporting.freshness import report_code_files

    names = {p.relative_to(ROOT / "bench").as_posix() for p in report_code_files()}
    imported = {
        "reporting/report.py",
        "reporting/figures.py",
        "metrics/score.py",
        "pipeline/isolation/runner.py",
    }
    assert imported <= names
    assert {"model/truthtable.py"} <= names and not any(n.startswith("cli/") for n in names)


def test_editing_one_extractor_changes_only_the_keys_that_use_it(tmp_path):
    copy = _copy_of_the_code(tmp_path)
    before = json.loads(_in_copy(copy, EXTRACTOR_HASHES))
    with open(copy / "extractors" / "cog.py", "a") as f:
        f.write("\n# edited\n")
    after = json.loads(_in_copy(copy, EXTRACTOR_HASHES))
    assert after["cog"] != before["cog"]
    assert after["robust"] != before["robust"]  # it builds on cog
    assert after["gaussian"] == before["gaussian"]
    with open(copy / "extractors" / "columns.py", "a") as f:
        f.write("\n# edited\n")
    shared = json.loads(_in_copy(copy, EXTRACTOR_HASHES))
    assert all(shared[n] != after[n] for n in shared)  # the shared column machinery covers all
