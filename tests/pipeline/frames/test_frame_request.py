"""Tests of bench.pipeline.frames.frame.FrameRequest: one request, one read of the scene."""

from __future__ import annotations

from bench.pipeline.frames.frame import FrameRequest, frame_key
from bench.render import scene
from tests.helpers.paths import SCENES


def test_a_request_reads_the_scene_once_however_many_keys_it_gives(monkeypatch):
    source = scene.resolve(SCENES / "profile_target.py")  # a Python scene: its defaults need the module
    assert source.kind == "python"
    calls = []
    real_load, real_hash = scene.load_module, scene.scene_hash
    monkeypatch.setattr(scene, "load_module", lambda path: calls.append("load") or real_load(path))
    monkeypatch.setattr(scene, "scene_hash", lambda *a, **k: calls.append("hash") or real_hash(*a, **k))
    request = FrameRequest(source, variant="llvm_ad_mono", spp=4, band=True, params={"laser_power": 0.01})
    keys = {request.key_for(seed=s, extra={"scan_shift_mm": f"{s * 0.5:.9g}"}) for s in range(5)}
    assert len(keys) == 5 and request.key == request.key
    assert calls == ["load", "hash"]


def test_request_keys_are_the_keys_of_frame_key():
    for name in ("profile_target", SCENES / "profile_target.py", "textbook_profile"):
        source = scene.resolve(name)
        request = FrameRequest(source, variant="llvm_ad_mono", spp=8, seed=3, band=True)
        assert request.key == frame_key(source, variant="llvm_ad_mono", spp=8, seed=3, band=True)
        extra = {"band": "10:20"}
        assert request.key_for(seed=4, extra=extra) == frame_key(
            source, variant="llvm_ad_mono", spp=8, seed=4, band=True, extra=extra
        )
