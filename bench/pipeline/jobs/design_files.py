"""The files of a design (``bench.pipeline.jobs.design``): the scene as Mitsuba XML and as a
Python scene, both declaring every sensor, laser and material figure as a parameter, and the
calibration target's meshes.

Both forms build the same scene: the ``scheimpflug`` camera and ``laser_sheet`` of the design, a
constant ambient light, the belt and the shapes (the user's part, or the target's blocks). A
material is a blend of a matte lobe (``*_albedo``) and a glossy aluminium GGX lobe (``*_roughness``,
GGX alpha) of weight ``*_specular`` (0: matte). ``exposure_time_us`` is passed to the sensor as a
string, ``auto`` or microseconds (the ``scheimpflug`` plugin reads both). A target's blocks are
matte (albedo :data:`TARGET_ALBEDO`), a calibration target's known finish, not a parameter.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bench import fileio

#: Albedo of the calibration target's blocks (matte).
TARGET_ALBEDO = 0.5
#: Parameters only the part's material uses (a target scene does not declare them).
PART_MATERIAL = ("part_albedo", "part_roughness", "part_specular")


def write_target_meshes(treads: np.ndarray, out_dir: Path) -> list[str]:
    """Write ``target_step<i>.ply`` (one block per tread above the belt); returns their shape ids."""
    from bench.render import geometry, user_mesh

    length = 200.0
    ids = []
    for i, (x0, x1, h) in enumerate(treads[treads[:, 2] > 0], start=1):
        section = np.array([[x0, 0.0], [x1, 0.0], [x1, h], [x0, h]])
        user_mesh.write_ply(geometry.extrude_section(section, length), Path(out_dir) / f"target_step{i}.ply")
        ids.append(f"target_step{i}")
    return ids


def write_scene(
    out_dir: Path, stem: str, doc: dict, sheet, shapes: list[str], treads: dict | None = None
) -> None:
    """Write ``stem.xml`` and ``stem.py`` with the belt and ``shapes`` (``part`` or target ids;
    each ``<id>.ply`` beside them). ``treads`` (the target's ``calibration_target`` entry) makes
    the Python form declare ``CALIBRATION_TARGET`` and ``CALIBRATION_MARGIN_MM``."""
    params = dict(doc["parameters"])
    if "part" not in shapes:
        params = {k: v for k, v in params.items() if k not in PART_MATERIAL}
    out_dir = Path(out_dir)
    fileio.write_text(out_dir / f"{stem}.xml", _xml(stem, doc, sheet, params, shapes, treads))
    fileio.write_text(out_dir / f"{stem}.py", _python(stem, doc, sheet, params, shapes, treads))


def _matrix(m) -> str:
    return " ".join(repr(float(v)) for v in np.asarray(m).ravel())


def _header(stem: str, doc: dict, sheet, treads) -> str:
    what = "the designed sensor over its calibration target" if treads else "the designed sensor and part"
    return (
        f"Designed by `laserbench design` from {Path(sheet.part).name} ({sheet.units}): {what}.\n"
        f"Triangulation angle {sheet.angle_deg:g} deg, standoff {sheet.standoff_mm:g} mm, field of view "
        f"{doc['fov_mm']:.4g} mm, range {doc['range_mm'][1]:.4g} mm.\n"
        f"{stem}.xml and {stem}.py are the same scene; figures in design.json. Units: mm.\n"
        "Every sensor, laser and material figure is a declared parameter (set NAME=VALUE);\n"
        "exposure_time_us is 'auto' or microseconds (design.json: auto estimate "
        f"{doc['exposure_time_us']:.4g} us)."
    )


def _xml_material(prefix: str | None) -> str:
    if prefix is None:
        return f"""        <bsdf type="diffuse">
            <spectrum name="reflectance" value="{TARGET_ALBEDO!r}"/>
        </bsdf>"""
    return f"""        <bsdf type="blendbsdf">
            <float name="weight" value="${prefix}_specular"/>
            <bsdf type="diffuse">
                <spectrum name="reflectance" value="${prefix}_albedo"/>
            </bsdf>
            <bsdf type="roughconductor">
                <string name="material" value="Al"/>
                <string name="distribution" value="ggx"/>
                <float name="alpha" value="${prefix}_roughness"/>
            </bsdf>
        </bsdf>"""


def _xml(stem: str, doc: dict, sheet, params: dict, shapes: list[str], treads) -> str:
    defaults = "\n".join(f'    <default name="{k}" value="{v}"/>' for k, v in params.items())
    laser = doc["laser"]
    shape_xml = []
    for sid in ["belt", *shapes]:
        prefix = "belt" if sid == "belt" else "part" if sid == "part" else None
        shape_xml.append(f"""    <shape type="ply" id="{sid}">
        <string name="filename" value="{sid}.ply"/>
        <boolean name="face_normals" value="true"/>
{_xml_material(prefix)}
    </shape>""")
    shapes_text = "\n\n".join(shape_xml)
    return f"""<?xml version="1.0" encoding="utf-8"?>
<!--
{_header(stem, doc, sheet, treads).replace("--", "- -")}
-->
<scene version="3.0.0">
{defaults}

    <integrator type="laser_split">
        <integer name="max_depth" value="1"/>
    </integrator>

    <sensor type="scheimpflug">
        <transform name="to_world">
            <matrix value="{_matrix(doc["camera_to_world"])}"/>
        </transform>
        <float name="focal_length" value="{doc["focal_length_mm"]!r}"/>
        <float name="f_number" value="$f_number"/>
        <float name="focus_distance" value="{doc["focus_distance_mm"]!r}"/>
        <float name="tilt" value="$tilt"/>
        <float name="pixel_pitch" value="{float(sheet.pixel_um)!r}"/>
        <string name="exposure_time_us" value="$exposure_time_us"/>
        <float name="quantum_efficiency" value="$quantum_efficiency"/>
        <float name="full_well_e" value="$full_well_e"/>
        <float name="read_noise_e" value="$read_noise_e"/>
        <float name="gain_counts_per_e" value="$gain_counts_per_e"/>
        <integer name="bits" value="$bits"/>
        <float name="speckle_contrast" value="$speckle_contrast"/>
        <film type="hdrfilm">
            <integer name="width" value="{sheet.width_px}"/>
            <integer name="height" value="{sheet.height_px}"/>
            <string name="pixel_format" value="luminance"/>
            <rfilter type="box"/>
        </film>
        <sampler type="multijitter">
            <integer name="sample_count" value="$spp"/>
            <integer name="seed" value="$seed"/>
        </sampler>
    </sensor>

    <emitter type="laser_sheet">
        <transform name="to_world">
            <matrix value="{_matrix(doc["laser_to_world"])}"/>
        </transform>
        <float name="power" value="$laser_power"/>
        <float name="fan_angle" value="{laser["fan_angle_deg"]!r}"/>
        <float name="waist" value="$waist"/>
        <float name="waist_distance" value="{laser["waist_distance_mm"]!r}"/>
        <float name="wavelength" value="{laser["wavelength_nm"]!r}"/>
    </emitter>

    <emitter type="constant">
        <spectrum name="radiance" value="$ambient_radiance"/>
    </emitter>

    <!-- Shapes whose id contains "belt" stay put during a scan; the others ride the belt along +y. -->
{shapes_text}
</scene>
"""


def _python(stem: str, doc: dict, sheet, params: dict, shapes: list[str], treads) -> str:
    laser = doc["laser"]
    shape_table = {
        sid: "belt" if sid == "belt" else "part" if sid == "part" else None for sid in ["belt", *shapes]
    }
    target = ""
    if treads:
        rows = ",\n".join(f"    {tuple(float(v) for v in t)!r}" for t in treads["treads"])
        target = (
            "#: Known treads (x_left, x_right, height) mm, read by `laserbench calibrate`.\n"
            f"CALIBRATION_TARGET = (\n{rows},\n)\n"
            "#: Columns closer than this to a tread's end are not used to calibrate (mm).\n"
            f"CALIBRATION_MARGIN_MM = {float(treads['margin_mm'])!r}\n"
        )
    return f'''"""{_header(stem, doc, sheet, treads)}

Contract of Python scenes: ``DEFAULTS`` and ``scene(**params) -> dict`` for ``mitsuba.load_dict``.
"""

from pathlib import Path

import numpy as np
import trimesh

from bench.render import scene_parts
from bench.render.scene import merged_params

HERE = Path(__file__).resolve().parent
DEFAULTS = {params!r}

CAMERA_TO_WORLD = np.array({doc["camera_to_world"]!r})
LASER_TO_WORLD = np.array({doc["laser_to_world"]!r})
#: Shape id -> material prefix of its declared parameters (None: the target's matte finish).
SHAPES = {shape_table!r}
{target}

def material(p, prefix):
    """The BSDF entry of a shape: matte + glossy GGX lobe of weight ``<prefix>_specular``."""
    if prefix is None:
        return scene_parts.diffuse({TARGET_ALBEDO!r})
    return {{
        "type": "blendbsdf",
        "weight": float(p[prefix + "_specular"]),
        "diffuse": scene_parts.diffuse(float(p[prefix + "_albedo"])),
        "gloss": {{
            "type": "roughconductor",
            "material": "Al",
            "distribution": "ggx",
            "alpha": float(p[prefix + "_roughness"]),
        }},
    }}


def scene(**params):
    import mitsuba as mi

    p = merged_params({stem!r}, DEFAULTS, params)
    sensor = {{
        "type": "scheimpflug",
        "to_world": mi.ScalarTransform4f(CAMERA_TO_WORLD),
        "focal_length": {doc["focal_length_mm"]!r},
        "f_number": float(p["f_number"]),
        "focus_distance": {doc["focus_distance_mm"]!r},
        "tilt": float(p["tilt"]),
        "pixel_pitch": {float(sheet.pixel_um)!r},
        "exposure_time_us": str(p["exposure_time_us"]),
        "quantum_efficiency": float(p["quantum_efficiency"]),
        "full_well_e": float(p["full_well_e"]),
        "read_noise_e": float(p["read_noise_e"]),
        "gain_counts_per_e": float(p["gain_counts_per_e"]),
        "bits": int(p["bits"]),
        "speckle_contrast": float(p["speckle_contrast"]),
        "film": {{
            "type": "hdrfilm",
            "width": {sheet.width_px},
            "height": {sheet.height_px},
            "pixel_format": "luminance",
            "rfilter": {{"type": "box"}},
        }},
        "sampler": {{"type": "multijitter", "sample_count": int(p["spp"]), "seed": int(p["seed"])}},
    }}
    out = {{
        "type": "scene",
        "integrator": {{"type": "laser_split", "max_depth": 1}},
        "sensor": sensor,
        "laser": scene_parts.laser_sheet(
            LASER_TO_WORLD,
            power=float(p["laser_power"]),
            fan_angle={laser["fan_angle_deg"]!r},
            waist=float(p["waist"]),
            waist_distance={laser["waist_distance_mm"]!r},
            wavelength={laser["wavelength_nm"]!r},
        ),
        "ambient": scene_parts.constant_ambient(float(p["ambient_radiance"])),
    }}
    for sid, prefix in SHAPES.items():
        out[sid] = scene_parts.mitsuba_mesh(sid, trimesh.load(HERE / (sid + ".ply")), material(p, prefix))
    return out
'''
