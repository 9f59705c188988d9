"""The Mitsuba plugins: laser radiometry, the Scheimpflug camera's geometry, crop windows."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.model import camera_model
from bench.render import geometry, rigs, scene, scene_parts

W, H, PITCH_UM, F_MM = 160, 120, 6.0, 8.0
CAMERA_HEIGHT = 600.0
LASER_HEIGHT = 400.0
ALBEDO = 0.5
POWER = 0.02
FAN_DEG = 40.0


def film(width=W, height=H, **crop):
    return {
        "type": "hdrfilm",
        "width": width,
        "height": height,
        "pixel_format": "luminance",
        "rfilter": {"type": "box"},
        **crop,
    }


def flat_scene(mi, sensor: dict) -> dict:
    """A Lambertian plane z = 0 under a downward laser whose line runs along world x."""
    T = mi.ScalarTransform4f
    return {
        "type": "scene",
        "integrator": {"type": "laser_split"},
        "sensor": sensor,
        "laser": {
            "type": "laser_sheet",
            "to_world": T().look_at(origin=[0, 0, LASER_HEIGHT], target=[0, 0, 0], up=[0, 1, 0]),
            "power": POWER,
            "fan_angle": FAN_DEG,
            "waist": 1.0,
            "waist_distance": LASER_HEIGHT,
        },
        "plane": {
            "type": "rectangle",
            "to_world": T().scale(500),
            "bsdf": {"type": "diffuse", "reflectance": ALBEDO},
        },
    }


def down_camera(mi, **extra) -> dict:
    T = mi.ScalarTransform4f
    return {
        "type": "scheimpflug",
        "to_world": T().look_at(origin=[0, 0, CAMERA_HEIGHT], target=[0, 0, 0], up=[0, 1, 0]),
        "focal_length": F_MM,
        "pixel_pitch": PITCH_UM,
        "film": film(**extra.pop("film", {})),
        "sampler": {"type": "independent", "sample_count": extra.pop("spp", 64)},
        **extra,
    }


def laser_image(mi, scene_dict, spp=64, seed=0) -> np.ndarray:
    img = np.array(mi.render(mi.load_dict(scene_dict), spp=spp, seed=seed))
    return img[..., -2]


def test_laser_line_integral_matches_closed_form(mi):
    """Σ_rows L·Δy over the line equals ρ/π · P / (Θ·d) on a flat Lambertian plane (within 2 %)."""
    img = laser_image(mi, flat_scene(mi, down_camera(mi)))
    dy_mm = PITCH_UM * 1e-3 * CAMERA_HEIGHT / F_MM  # plane parallel to the sensor: uniform footprint
    measured = img[:, W // 2 - 5 : W // 2 + 5].sum(axis=0).mean() * dy_mm
    expected = ALBEDO / math.pi * POWER / (math.radians(FAN_DEG) * LASER_HEIGHT)
    assert measured == pytest.approx(expected, rel=0.02)


def test_laser_is_zero_outside_the_fan(mi):
    """The fan ends at ±Θ/2: columns beyond the edge get no laser light."""
    T = mi.ScalarTransform4f
    # A wide view (f = 1.5 mm) so the fan edge at x = ±d·tan(20°) = ±145.6 mm is in the image.
    sensor = down_camera(mi, focal_length=1.5, spp=16)
    img = laser_image(mi, flat_scene(mi, sensor), spp=16)
    model = camera_model.CameraModel(
        np.array(T().look_at(origin=[0, 0, CAMERA_HEIGHT], target=[0, 0, 0], up=[0, 1, 0]).matrix),
        1.5,
        0.0,
        math.inf,
        0.0,
        PITCH_UM,
        W,
        H,
    )
    edge = LASER_HEIGHT * math.tan(math.radians(FAN_DEG / 2))
    cols, _ = model.project(np.array([[edge + 8, 0, 0], [edge - 8, 0, 0]]))
    outside, inside = int(round(cols[0])), int(round(cols[1]))
    assert img[:, outside].max() == 0
    assert img[:, inside].max() > 0


def test_pinhole_untilted_equals_perspective(mi):
    """f_number 0, tilt 0, focus at infinity: the same image as Mitsuba's perspective camera."""
    T = mi.ScalarTransform4f
    fov = math.degrees(2 * math.atan(W * PITCH_UM * 1e-3 / (2 * F_MM)))
    view = T().look_at(origin=[30, -250, 550], target=[0, 0, 0], up=[0, 0, 1])
    sampler = {"type": "independent", "sample_count": 16}
    ours = {
        "type": "scheimpflug",
        "to_world": view,
        "focal_length": F_MM,
        "pixel_pitch": PITCH_UM,
        "film": film(),
        "sampler": sampler,
    }
    theirs = {
        "type": "perspective",
        "to_world": view,
        "fov": fov,
        "fov_axis": "x",
        "film": film(),
        "sampler": sampler,
    }
    a = laser_image(mi, flat_scene(mi, ours), spp=16)
    b = laser_image(mi, flat_scene(mi, theirs), spp=16)
    assert a.max() > 0
    assert np.abs(a - b).sum() / np.abs(b).sum() < 0.01
    # Line centre per column agrees to a small fraction of a pixel.
    rows = np.arange(H)[:, None]
    lit = b.sum(axis=0) > 0.2 * b.sum(axis=0).max()
    ca = (a * rows).sum(0)[lit] / a.sum(0)[lit]
    cb = (b * rows).sum(0)[lit] / b.sum(0)[lit]
    assert np.median(np.abs(ca - cb)) < 0.02


def test_crop_window_renders_the_same_pixels(mi):
    """A crop window renders the same part of the image as the full film."""
    full = laser_image(mi, flat_scene(mi, down_camera(mi, spp=32)), spp=32)
    crop = {"crop_offset_x": 40, "crop_offset_y": 40, "crop_width": 80, "crop_height": 40}
    part = laser_image(mi, flat_scene(mi, down_camera(mi, spp=32, film=crop)), spp=32)
    assert part.shape == (40, 80)
    ref = full[40:80, 40:120]
    rows = np.arange(40)[:, None]
    centre = lambda img: (img * rows).sum(0) / img.sum(0)  # noqa: E731
    # Monte Carlo noise only: a wrong crop mapping would shift or stretch the line by pixels.
    assert np.median(np.abs(centre(part) - centre(ref))) < 0.03
    assert np.max(np.abs(centre(part) - centre(ref))) < 0.15
    assert part.sum() == pytest.approx(ref.sum(), rel=0.02)


def _ramp_scene(mi, profile_module, tilt: float, focus: float, f_number: float) -> dict:
    """Profile-target camera and laser over a ramp rising 0 -> 300 mm across the image."""
    ramp = geometry.extrude_section(np.array([[-130.0, 0.0], [130.0, 0.0], [130.0, 300.0]]), 200.0)
    mesh = scene_parts.mitsuba_mesh("ramp", ramp, {"type": "diffuse", "reflectance": 0.5})
    d = profile_module.scene(f_number=f_number, tilt=tilt, speckle_contrast=0.0)
    for key in ("prism", "bump", "belt", "ambient"):
        d.pop(key)
    d["ramp"] = mesh
    d["sensor"]["focus_distance"] = focus
    return d


def _line_widths(img: np.ndarray) -> np.ndarray:
    """Per-column rms width (px) of the laser line around its peak."""
    rows = np.arange(img.shape[0])[:, None]
    peak = img.argmax(axis=0)
    mask = np.abs(rows - peak) <= 12
    w = img * mask
    mean = (w * rows).sum(0) / w.sum(0)
    return np.sqrt((w * (rows - mean) ** 2).sum(0) / w.sum(0))


@pytest.mark.slow  # renders of the tilted and untilted camera (~4 s)
def test_scheimpflug_tilt_keeps_the_line_in_focus(mi, profile_module):
    """With the Scheimpflug tilt the line width is nearly constant across the image; untilted with a
    wide aperture, focused at the middle, it grows toward the ends.

    The width is compared with a pinhole render of the same geometry: the excess
    sqrt(w² - w_pinhole²) is the defocus blur (magnification alone changes w along the ramp).
    """
    tw = rigs.PROFILE_RIG.camera_to_world
    focus, tilt = rigs.PROFILE_RIG.focus_and_tilt()
    cols = np.arange(40, 600, 40)

    def widths(tilt_deg, focus_mm, f_number):
        img = laser_image(mi, _ramp_scene(mi, profile_module, tilt_deg, focus_mm, f_number), spp=32)
        return _line_widths(img)[cols]

    pinhole = widths(tilt, focus, 0.0)
    excess = lambda w: np.sqrt(np.maximum(w**2 - pinhole**2, 0.0))  # noqa: E731
    tilted = excess(widths(tilt, focus, 1.0))
    # Untilted, focused on the ramp's line at the image centre (x = 0, 150 mm up the ramp).
    mid = np.array([0.0, 150.0 * math.tan(math.radians(rigs.PROFILE_LASER_SLANT_DEG)), 150.0])
    axial = float((np.linalg.inv(tw) @ np.append(mid, 1.0))[2])
    untilted = excess(widths(0.0, axial, 1.0))
    assert tilted.max() < 0.35, tilted
    ends = np.r_[untilted[:2], untilted[-2:]].mean()
    centre = untilted[len(cols) // 2 - 1 : len(cols) // 2 + 1].mean()
    assert ends > 1.0 and ends > 3 * centre, untilted


def test_image_distance_follows_the_thin_lens_equation():
    assert camera_model.image_distance(8.0, math.inf) == 8.0
    assert camera_model.image_distance(8.0, 400.0) == pytest.approx(8.0 * 400 / 392)
    with pytest.raises(ValueError, match="focus_distance"):
        camera_model.image_distance(8.0, 8.0)


@pytest.mark.parametrize("rig", [rigs.PROFILE_RIG, rigs.electrode_rig(0.1)], ids=["profile", "electrode"])
def test_scheimpflug_condition_holds(rig):
    """tan β = (s_i / s_o)·tan α for the rig's tilt (α: sheet vs lens plane)."""
    tw, m, f = rig.camera_to_world, rig.laser_to_world, rig.focal_length
    so, beta = rig.focus_and_tilt()
    n_local = np.linalg.inv(tw)[:3, :3] @ m[:3, 1]
    # α: angle between the sheet and the lens plane (z = 0 in camera space), about the x axis.
    alpha = math.atan2(abs(n_local[1]), abs(n_local[2]))
    si = camera_model.image_distance(f, so)
    assert math.tan(math.radians(abs(beta))) == pytest.approx(si / so * math.tan(alpha), rel=1e-6)


def test_bad_plugin_parameters_name_the_parameter(mi):
    with pytest.raises(Exception, match="fan_angle"):
        mi.load_dict({"type": "laser_sheet", "fan_angle": 200.0})
    with pytest.raises(Exception, match="power"):
        mi.load_dict({"type": "laser_sheet", "power": -1.0})
    with pytest.raises(Exception, match="tilt"):
        mi.load_dict({"type": "scheimpflug", "tilt": 60.0, "film": film()})
    with pytest.raises(Exception, match="unreferenced"):
        mi.load_dict({"type": "laser_sheet", "powr": 1.0})


@pytest.mark.parametrize(
    ("props", "message"),
    [
        ({"type": "laser_split", "max_depth": 0}, "laser_split: parameter 'max_depth' must be >= 1, got 0"),
        (
            {"type": "laser_subsurface", "max_depth": 0},
            "laser_subsurface: parameter 'max_depth' must be >= 1",
        ),
        ({"type": "laser_subsurface", "sigma_t": 0.0}, "parameter 'sigma_t' must be > 0, got 0.0"),
        ({"type": "laser_subsurface", "sigma_t": float("nan")}, "parameter 'sigma_t' must be > 0, got nan"),
        ({"type": "laser_subsurface", "albedo": 1.5}, r"parameter 'albedo' must be in \[0, 1\], got 1.5"),
        ({"type": "laser_subsurface", "albedo": -0.1}, r"parameter 'albedo' must be in \[0, 1\]"),
        ({"type": "laser_split", "max_dept": 2}, "unreferenced"),
        ({"type": "laser_subsurface", "albedos": 0.5}, "unreferenced"),
    ],
)
def test_bad_integrator_properties_name_the_property(mi, props, message):
    with pytest.raises(Exception, match=message):
        mi.load_dict(props)


def test_integrators_read_every_property_with_its_default(mi):
    split = mi.load_dict({"type": "laser_split", "ambient": False, "visibility_shortcut": False})
    assert split.property_values() == {
        "max_depth": 1,
        "ambient": False,
        "laser": True,
        "visibility_shortcut": False,
        "indirect_laser": False,
    }
    assert (split.gather_ambient, split.gather_laser) == (False, True)
    deep = mi.load_dict({"type": "laser_subsurface", "max_depth": 4, "albedo": 0.0})
    assert deep.property_values() == {"max_depth": 4, "sigma_t": 1.0, "albedo": 0.0}
    assert split.aov_names() == deep.aov_names() == ["laser", "ambient"]


def test_scene_loader_rejects_undeclared_parameters(variant):
    src = scene.resolve("profile_target")
    with pytest.raises(scene.SceneError, match="unknown scene parameter"):
        scene.load(src, exposure=3)


@pytest.mark.parametrize("order", ["bench-first", "mitsuba-first"])
def test_import_bench_registers_the_plugins_for_plain_mitsuba(order, tmp_path):
    """After `import bench`, mitsuba.load_file loads a bench scene, in any variant set later."""
    import subprocess
    import sys

    first, second = ("import bench", "import mitsuba as mi")
    if order == "mitsuba-first":
        first, second = second, first
    code = "\n".join(
        [
            first,
            second,
            f"sc = mi.load_file({str(scene.SCENES_DIR / 'profile_target.xml')!r}, spp='1')",
            "print(mi.variant(), type(sc.sensors()[0]).__name__)",
            "mi.set_variant('llvm_ad_rgb')",
            f"sc = mi.load_file({str(scene.SCENES_DIR / 'profile_target.xml')!r}, spp='1')",
            "img = mi.render(sc, spp=1)",
            "print(mi.variant(), type(sc.sensors()[0]).__name__, img.shape)",
        ]
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=tmp_path
    )
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.split("\n")
    assert lines[0] == "llvm_ad_mono ScheimpflugSensor"
    assert lines[1].startswith("llvm_ad_rgb ScheimpflugSensor (480, 640,")


@pytest.mark.parametrize("max_depth", [1, 2])
def test_visibility_shortcut_gives_the_same_pixels(mi, max_depth):
    """Ending the last ambient bounce with ``ray_test`` (environment-only ambient) reproduces the
    full-intersection estimate pixel for pixel, laser and ambient AOVs, with an occluder casting
    ambient shadows and a glossy floor."""
    T = mi.ScalarTransform4f
    frames = []
    for shortcut in (True, False):
        d = flat_scene(mi, down_camera(mi, spp=8))
        d["integrator"] = {"type": "laser_split", "max_depth": max_depth, "visibility_shortcut": shortcut}
        d["plane"]["bsdf"] = {"type": "roughplastic", "alpha": 0.2}
        d["ambient"] = {"type": "constant", "radiance": 0.3}
        d["block"] = {"type": "cube", "to_world": T().translate([10, 5, 10]).scale(8)}
        frames.append(np.array(mi.render(mi.load_dict(d), spp=8, seed=3)))
    assert frames[0][..., -1].std() > 0  # ambient shadows and the glossy lobe vary
    np.testing.assert_array_equal(frames[0], frames[1])


def test_area_lights_still_reach_the_ambient(mi):
    """With an emissive shape in the scene the shortcut is off: an area light facing the camera
    shows up in the ambient AOV at its radiance, and lights the floor around it."""
    T = mi.ScalarTransform4f
    d = flat_scene(mi, down_camera(mi, spp=4))
    d["lamp"] = {
        "type": "rectangle",
        "to_world": T().translate([0, 0, 50]).scale(20),
        "emitter": {"type": "area", "radiance": 1.0},
    }
    # Out of view: reaches the floor only through a sampled bounce.
    d["bulb"] = {
        "type": "sphere",
        "center": [150, 0, 60],
        "radius": 40,
        "emitter": {"type": "area", "radiance": 1.0},
    }
    img = np.array(mi.render(mi.load_dict(d), spp=4, seed=1))
    ambient = img[..., -1]
    assert ambient.max() == pytest.approx(1.0, rel=1e-3)
    floor = ambient < 0.5
    assert (ambient[floor] > 0).mean() > 0.1


def test_indirect_laser_leaves_out_the_first_interaction_only(variant):
    """``indirect_laser``: no laser light at depth 1 (only a first interaction there); at depth 3 on
    the glossy prism some, and less than all the laser light of the same depth."""
    import mitsuba as mi

    from bench.render import radiance as render

    loaded = scene.load(scene.resolve("profile_target"))

    def laser_sum(**props):
        integrator = mi.load_dict({"type": "laser_split", "ambient": False, **props})
        image = mi.render(loaded.scene, integrator=integrator, spp=4, seed=render._opaque_seed(3))
        return float(np.array(image)[..., -2].sum())

    assert laser_sum(max_depth=1, indirect_laser=True) == 0.0
    indirect, total = laser_sum(max_depth=3, indirect_laser=True), laser_sum(max_depth=3)
    assert 0.0 < indirect < 0.5 * total
