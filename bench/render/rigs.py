"""The camera-and-laser rigs of the bench's built-in scenes: one source for every pose and optic.

A :class:`Rig` is what a built-in scene shares with its siblings apart from its shapes: the
Scheimpflug camera (pose, focal length, pixel pitch, film size), the laser sheet (pose, fan angle,
waist, wavelength) and the sensor and light settings the scenes declare as parameters
(``defaults``). :meth:`Rig.scene` builds the whole ``mitsuba.load_dict`` dictionary around a
scene's shapes, so a scene module states only its geometry, materials and integrator.

* :data:`PROFILE_RIG`: f = 8 mm, 505 mm from the belt line, 10.6° from vertical in y-z, the belt
  line imaged near row 360; a 10 mW sheet from 450 mm above the belt, slanted 5° in y-z, its fan
  axis turned 12° toward +x. Used by profile_target, profile_target_untilted, calibration_steps,
  ghost_corner, translucent_block and scan_target.
* :func:`electrode_rig`: f = 50 mm at 180 mm from the aim point, 30° from vertical; a 1 mW sheet
  from 150 mm at 30°, turned 20° toward -x (high magnification, electrode_burr).

In both the camera looks from the -y side and the laser stands on the +y side. The XML twins of
these scenes carry the same numbers as literals (12 significant digits);
``tests/render/test_scenes_xml.py`` checks every twin against its Python scene.

World frame: x along the laser line, y the scan direction, z up, belt top z = 0. Units: mm, deg
(pixel pitch µm, wavelength nm). numpy only at import; Mitsuba is imported when a scene is built.
"""

from __future__ import annotations

import dataclasses
import math
import types
from collections.abc import Mapping
from typing import Any

import numpy as np

from bench.model.camera_model import image_distance, look_at, scheimpflug_setup
from bench.render import scene_parts

#: The conveyor belt of the profile rig's scenes: matte, albedo 0.5.
BELT_MATERIAL = scene_parts.diffuse(0.5)


@dataclasses.dataclass(frozen=True, eq=False)
class Rig:
    """Camera, laser and declared settings of a family of built-in scenes.

    Attributes
    ----------
    camera_to_world : (4, 4) float64, read-only
        Camera-local -> world (mm); the camera looks along local +z.
    laser_to_world : (4, 4) float64, read-only
        Laser-local -> world (mm): the sheet emits along local +z from the virtual origin, its
        normal is local y.
    focal_length : float
        Lens focal length (mm).
    fan_angle : float
        Full fan angle of the sheet (deg).
    waist : float
        1/e² half-thickness of the sheet at its waist (mm).
    waist_distance : float
        Distance of the waist from the virtual origin (mm).
    defaults : Mapping[str, Any], read-only
        The parameters the rig's scenes declare, with their defaults: ``spp``, ``seed``,
        ``exposure_time_us``, ``laser_power`` (W), ``speckle_contrast``, ``ambient_radiance``
        (W/(mm² sr)), ``f_number``.
    pixel_pitch : float
        Pixel pitch (µm).
    width, height : int
        Film size (px).
    wavelength : float
        Laser wavelength (nm).
    """

    camera_to_world: np.ndarray
    laser_to_world: np.ndarray
    focal_length: float
    fan_angle: float
    waist: float
    waist_distance: float
    defaults: Mapping[str, Any]
    pixel_pitch: float = 6.0
    width: int = 640
    height: int = 480
    wavelength: float = 660.0

    def focus_and_tilt(self) -> tuple[float, float]:
        """Axial distance to the laser sheet (mm) and the Scheimpflug tilt (deg) that focuses it."""
        m = self.laser_to_world
        return scheimpflug_setup(self.camera_to_world, self.focal_length, m[:3, 3], m[:3, 1])

    def scene(
        self,
        params: Mapping[str, Any],
        shapes: Mapping[str, tuple[Any, dict]],
        *,
        integrator: dict | None = None,
        tilt: float | None = None,
        waist: float | None = None,
    ) -> dict:
        """The scene as a ``mitsuba.load_dict`` dictionary: integrator, camera, laser, ambient, shapes.

        Parameters
        ----------
        params : Mapping
            The scene's effective parameters (its DEFAULTS merged with overrides); read here:
            the keys of :attr:`defaults`.
        shapes : Mapping[str, (trimesh.Trimesh, dict)]
            ``{id: (mesh, bsdf dict)}`` in scene order; ids containing "belt" stay put in a scan.
        integrator : dict, optional
            The integrator entry (default ``laser_split``, direct light only).
        tilt : float, optional
            Sensor tilt (deg); None: the Scheimpflug tilt for the laser sheet.
        waist : float, optional
            The sheet's waist (mm); None: the rig's.
        """
        focus, scheimpflug_tilt = self.focus_and_tilt()
        sensor = scene_parts.scheimpflug_sensor(
            self.camera_to_world,
            focal_length=self.focal_length,
            focus_distance=focus,
            tilt=scheimpflug_tilt if tilt is None else float(tilt),
            params=params,
            pixel_pitch=self.pixel_pitch,
            width=self.width,
            height=self.height,
        )
        laser = scene_parts.laser_sheet(
            self.laser_to_world,
            power=params["laser_power"],
            fan_angle=self.fan_angle,
            waist=self.waist if waist is None else waist,
            waist_distance=self.waist_distance,
            wavelength=self.wavelength,
        )
        return {
            "type": "scene",
            "integrator": integrator or {"type": "laser_split", "max_depth": 1},
            "sensor": sensor,
            "laser": laser,
            "ambient": scene_parts.constant_ambient(params["ambient_radiance"]),
            **{name: scene_parts.mitsuba_mesh(name, mesh, bsdf) for name, (mesh, bsdf) in shapes.items()},
        }


def sheet_frame(slant_deg: float, yaw_deg: float) -> np.ndarray:
    """(3, 3) laser axes as columns (x, sheet normal, beam axis z) of a sheet from the +y side.

    The sheet leans ``slant_deg`` from vertical in y-z (the beam travels down toward -y); within
    the sheet the fan axis turns ``yaw_deg`` toward +x.
    """
    slant, yaw = math.radians(slant_deg), math.radians(yaw_deg)
    down = np.array([0.0, -math.sin(slant), -math.cos(slant)])
    normal = np.array([0.0, math.cos(slant), -math.sin(slant)])
    z = math.cos(yaw) * down + math.sin(yaw) * np.array([1.0, 0.0, 0.0])
    return np.column_stack([np.cross(normal, z), normal, z])


def _frozen(matrix: np.ndarray) -> np.ndarray:
    matrix.setflags(write=False)  # shared by every scene of the rig: nobody may edit it in place
    return matrix


# ------------------------------------------------------------------------------ the profile rig
PROFILE_CAMERA_VIEW_DEG = 10.6  # chief ray to the belt line, from vertical in y-z
PROFILE_CAMERA_DISTANCE = 505.0  # from the belt line (mm)
PROFILE_BELT_ROW = 360.0  # image row of the belt line (px)
PROFILE_LASER_SLANT_DEG = 5.0  # sheet tilt from vertical in y-z, laser on the +y side
PROFILE_LASER_YAW_DEG = 12.0  # fan axis turned toward +x within the sheet
PROFILE_LASER_ORIGIN = (-115.0, 450.0)  # (x, height) of the virtual origin (mm)


def _profile_rig() -> Rig:
    focal_length, pixel_pitch, width, height = 8.0, 6.0, 640, 480
    # Camera: from -y, aimed above the belt line so that the line lands below the image centre.
    view = math.radians(PROFILE_CAMERA_VIEW_DEG)
    position = PROFILE_CAMERA_DISTANCE * np.array([0.0, -math.sin(view), math.cos(view)])
    si = image_distance(focal_length, PROFILE_CAMERA_DISTANCE)
    delta = math.atan((PROFILE_BELT_ROW + 0.5 - height / 2) * pixel_pitch * 1e-3 / si)
    axis = np.array([0.0, math.sin(view + delta), -math.cos(view + delta)])
    camera = look_at(position, position + axis, (0.0, 0.0, 1.0))
    # Laser: the sheet meets the belt top (z = 0) on the line y = 0.
    x0, h0 = PROFILE_LASER_ORIGIN
    laser = np.eye(4)
    laser[:3, :3] = sheet_frame(PROFILE_LASER_SLANT_DEG, PROFILE_LASER_YAW_DEG)
    laser[:3, 3] = (x0, h0 * math.tan(math.radians(PROFILE_LASER_SLANT_DEG)), h0)
    return Rig(
        camera_to_world=_frozen(camera),
        laser_to_world=_frozen(laser),
        focal_length=focal_length,
        fan_angle=60.0,
        waist=1.2,
        waist_distance=450.0,
        defaults=types.MappingProxyType(
            {
                "spp": 16,
                "seed": 0,
                "exposure_time_us": 1102.0,
                "laser_power": 0.01,
                "speckle_contrast": 0.1,
                "ambient_radiance": 6.23e-7,
                "f_number": 4.0,
            }
        ),
        pixel_pitch=pixel_pitch,
        width=width,
        height=height,
    )


#: The rig of profile_target and the scenes built on it.
PROFILE_RIG = _profile_rig()


# ----------------------------------------------------------------------------- the electrode rig
ELECTRODE_CAMERA_VIEW_DEG = 30.0  # from vertical in y-z, camera on the -y side
ELECTRODE_CAMERA_DISTANCE = 180.0  # from the aim point (mm)
ELECTRODE_LASER_SLANT_DEG = 30.0  # from vertical in y-z, laser on the +y side
ELECTRODE_LASER_YAW_DEG = -20.0  # fan axis turned toward -x within the sheet
ELECTRODE_LASER_DISTANCE = 150.0  # virtual origin to the aim point along the beam axis (mm)


def electrode_rig(aim_height: float) -> Rig:
    """The high-magnification rig (m ≈ 0.38, 15.6 µm/px), camera and laser centred on the point
    (0, 0, ``aim_height``) (mm): electrode_burr aims at its foil top."""
    target = np.array([0.0, 0.0, float(aim_height)])
    view = math.radians(ELECTRODE_CAMERA_VIEW_DEG)
    position = target + ELECTRODE_CAMERA_DISTANCE * np.array([0.0, -math.sin(view), math.cos(view)])
    laser = np.eye(4)
    laser[:3, :3] = sheet_frame(ELECTRODE_LASER_SLANT_DEG, ELECTRODE_LASER_YAW_DEG)
    laser[:3, 3] = target - ELECTRODE_LASER_DISTANCE * laser[:3, 2]  # the centre ray hits the target
    return Rig(
        camera_to_world=_frozen(look_at(position, target, (0.0, 0.0, 1.0))),
        laser_to_world=_frozen(laser),
        focal_length=50.0,
        fan_angle=6.0,
        waist=0.03,
        waist_distance=ELECTRODE_LASER_DISTANCE,
        defaults=types.MappingProxyType(
            {
                "spp": 16,
                "seed": 0,
                "exposure_time_us": 130.0,
                "laser_power": 0.001,
                "speckle_contrast": 0.1,
                "ambient_radiance": 2e-7,
                "f_number": 8.0,
            }
        ),
    )
