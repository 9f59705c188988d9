"""Building blocks of Python scenes: the bench's camera, laser, ambient light, matte material and
meshes as ``mitsuba.load_dict`` entries, so each scene module states only what is its own (the
built-in scenes' rigs assemble them: ``bench.render.rigs``).

Units are mm. Mitsuba is imported only when a part is built (scene modules are also imported on
the cached path, which never renders).
"""

from __future__ import annotations

import numpy as np

#: Sensor electronics shared by the bench scenes (the XML scenes carry the same literals).
ELECTRONICS = {"quantum_efficiency": 0.6, "full_well_e": 10000.0, "read_noise_e": 5.0, "bits": 8}


def scheimpflug_sensor(
    to_world: np.ndarray,
    *,
    focal_length: float,
    focus_distance: float,
    tilt: float,
    params: dict,
    pixel_pitch: float = 6.0,
    width: int = 640,
    height: int = 480,
) -> dict:
    """The ``scheimpflug`` camera entry; ``params`` supplies f_number, exposure_time_us,
    speckle_contrast, spp and seed (a scene's DEFAULTS merged with overrides)."""
    import mitsuba as mi

    return {
        "type": "scheimpflug",
        "to_world": mi.ScalarTransform4f(to_world),
        "focal_length": float(focal_length),
        "f_number": float(params["f_number"]),
        "focus_distance": float(focus_distance),
        "tilt": float(tilt),
        "pixel_pitch": float(pixel_pitch),
        "exposure_time_us": float(params["exposure_time_us"]),
        **ELECTRONICS,
        "speckle_contrast": float(params["speckle_contrast"]),
        "film": {
            "type": "hdrfilm",
            "width": int(width),
            "height": int(height),
            "pixel_format": "luminance",
            "rfilter": {"type": "box"},
        },
        "sampler": {"type": "multijitter", "sample_count": int(params["spp"]), "seed": int(params["seed"])},
    }


def laser_sheet(
    to_world: np.ndarray,
    *,
    power: float,
    fan_angle: float,
    waist: float,
    waist_distance: float,
    wavelength: float = 660.0,
) -> dict:
    """The ``laser_sheet`` entry (power W, angles deg, lengths mm, wavelength nm); the transform
    stays float64 (the truth needs it)."""
    import mitsuba as mi

    return {
        "type": "laser_sheet",
        "to_world": mi.ScalarTransform4d(to_world),
        "power": float(power),
        "fan_angle": float(fan_angle),
        "waist": float(waist),
        "waist_distance": float(waist_distance),
        "wavelength": float(wavelength),
    }


def diffuse(albedo: float) -> dict:
    """A matte (Lambertian) BSDF entry of uniform ``albedo``."""
    return {"type": "diffuse", "reflectance": {"type": "spectrum", "value": albedo}}


def constant_ambient(radiance: float) -> dict:
    """A uniform environment of ``radiance`` W/(mm² sr): the hall's ambient light."""
    return {"type": "constant", "radiance": {"type": "spectrum", "value": float(radiance)}}


def mitsuba_mesh(name: str, mesh, bsdf: dict):
    """A trimesh mesh as an in-memory ``mitsuba.Mesh`` (face normals, like the XML's PLYs)."""
    import mitsuba as mi

    props = mi.Properties()
    props["bsdf"] = mi.load_dict(bsdf)
    props["face_normals"] = True
    out = mi.Mesh(name, len(mesh.vertices), len(mesh.faces), props=props, has_vertex_normals=False)
    params = mi.traverse(out)
    params["vertex_positions"] = mi.Float(np.asarray(mesh.vertices, dtype=np.float32).ravel())
    params["faces"] = mi.UInt32(np.asarray(mesh.faces, dtype=np.uint32).ravel())
    params.update()
    return out
