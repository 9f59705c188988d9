"""Second fault campaign (issue 25), render side: --set spp/seed merged with the options, parameter
ranges and the film size checked before Mitsuba, unreadable scene folders skipped, only real scene
files listed, a usermesh converted under the cache and verified, parts bounded in triangles."""

import os
import struct
import warnings

import numpy as np
import pytest

from bench.render import mitsuba_env, param_check, scene, scene_checks, user_mesh


def test_set_spp_and_seed_merge_with_the_options():
    assert scene.load_overrides({"spp": 2}, spp=None, seed=None) == {"spp": 2}
    assert scene.load_overrides({"seed": 3}, spp=1, seed=None) == {"seed": 3, "spp": 1}
    assert scene.load_overrides({"spp": 2}, spp=2) == {"spp": 2}
    with pytest.raises(scene.SceneError, match="disagree"):
        scene.load_overrides({"spp": 2}, spp=4)


@pytest.mark.parametrize("name", ["exposure_time_us", "f_number"])
def test_overflowing_parameters_are_refused_by_range(name):
    with pytest.raises(ValueError, match=f"'{name}' = 1e\\+308 is outside"):
        param_check.check_ranges("s.xml", {name: 1e308})
    param_check.check_ranges("s.xml", {"exposure_time_us": "130", "f_number": "8", "tilt": None})


def test_a_huge_film_is_refused_before_allocating(tmp_path):
    xml = tmp_path / "s.xml"
    xml.write_text(
        '<scene version="3.0.0"><default name="width" value="640"/><sensor type="perspective">'
        '<film type="hdrfilm"><integer name="width" value="$width"/><integer name="height" value="480"/>'
        "</film></sensor></scene>"
    )
    size = scene_checks.xml_film_size(xml, {"width": "20000"})
    assert size == ("20000", "480")
    scene_checks.check_film_size("s", *scene_checks.xml_film_size(xml, {"width": "640"}))
    with pytest.raises(ValueError, match="20000 x 20000 = 400000000 pixels, more than the 16777216"):
        scene_checks.check_film_size("s", 20000, 20000)
    assert scene_checks.dict_film_size({"s": {"type": "x", "film": {"type": "hdrfilm", "width": 9}}}) == (
        9,
        576,
    )


def test_an_unusable_scene_path_folder_is_skipped_with_a_warning(tmp_path, monkeypatch):
    not_a_folder = tmp_path / "file"
    not_a_folder.write_text("")
    monkeypatch.setenv("LASERBENCH_SCENE_PATH", str(not_a_folder))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        found = scene.resolve("textbook_profile")
    assert found.name == "textbook_profile"
    assert any("skipping" in str(w.message) for w in caught)


def test_the_unknown_scene_message_lists_real_scene_files_only(tmp_path, monkeypatch):
    (tmp_path / "real.xml").write_text("<scene/>")
    (tmp_path / ".#real.xml").symlink_to("user@host.1234")  # an editor's lock: a dangling link
    (tmp_path / "dangling.py").symlink_to(tmp_path / "gone.py")
    (tmp_path / "loop.xml").symlink_to(tmp_path / "loop.xml")
    (tmp_path / "backup.xml~").write_text("")
    monkeypatch.setenv("LASERBENCH_SCENE_PATH", str(tmp_path))
    with pytest.raises(scene.SceneError) as exc:
        scene.resolve("nosuch")
    text = str(exc.value)
    assert "real" in text and "textbook_profile" in text
    assert not any(bad in text for bad in ("#real", "dangling", "loop", "backup"))


def test_a_bare_file_name_with_its_suffix_is_looked_up_like_a_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert scene.resolve("textbook_profile.py").name == "textbook_profile"


def test_backend_messages_are_cut_at_a_word_not_mid_word():
    text = "RuntimeError: " + "cuInit failed " * 40
    clipped = mitsuba_env._clip(text)
    assert clipped.startswith("RuntimeError:") and clipped.endswith("...") and len(clipped) <= 205


def _box_stl(path):
    import trimesh

    trimesh.creation.box(extents=(20, 20, 20)).export(path)


def test_rotate_nan_names_the_parameter(tmp_path):
    _box_stl(tmp_path / "box.stl")
    with pytest.raises(user_mesh.MeshError, match="rotate_deg must be three finite angles"):
        user_mesh.load_part(tmp_path / "box.stl", units="mm", rotate_deg=(float("nan"), 0, 0))


def test_a_part_over_the_triangle_limit_is_refused_from_its_header(tmp_path, monkeypatch):
    path = tmp_path / "huge.stl"
    path.write_bytes(b"\0" * 80 + struct.pack("<I", 10_000_000))  # claims 10M triangles, holds none
    assert user_mesh.triangle_count(path) == 10_000_000
    with pytest.raises(user_mesh.MeshError, match="10000000 triangles, more than the 1048576"):
        user_mesh.read_mesh(path)
    _box_stl(tmp_path / "box.stl")
    assert user_mesh.triangle_count(tmp_path / "box.stl") == 12
    monkeypatch.setenv("LASERBENCH_MAX_MESH_MB", "0.005")  # 5 triangles' worth
    with pytest.raises(user_mesh.MeshError, match="12 triangles"):
        user_mesh.read_mesh(tmp_path / "box.stl")


def test_usermesh_conversions_live_under_the_cache_and_are_verified(tmp_path):
    _box_stl(tmp_path / "box.stl")
    xml = tmp_path / "s.xml"
    xml.write_text(
        '<scene version="3.0.0"><shape type="usermesh"><string name="filename" value="box.stl"/>'
        '<string name="units" value="mm"/></shape></scene>'
    )
    cache = tmp_path / "cache"
    text = user_mesh.expand_xml(xml, cache_root=cache)
    (ply,) = (cache / user_mesh.CONVERSIONS_DIR).glob("*.ply")
    assert str(ply) in text
    good = ply.read_bytes()
    import trimesh

    trimesh.creation.box(extents=(60, 60, 60)).export(ply)  # tampered: a 60 mm box in its place
    user_mesh.expand_xml(xml, cache_root=cache)
    assert ply.read_bytes() == good
    os.unlink(ply)
    ply.symlink_to("/dev/zero")
    user_mesh.expand_xml(xml, cache_root=cache)
    assert not ply.is_symlink() and ply.read_bytes() == good
    assert np.isclose(trimesh.load(ply).extents.max(), 20)
