"""``scheimpflug``: a thin-lens camera with a tilted image plane, as a Mitsuba 3 sensor.

The ray geometry is the one documented in :mod:`bench.model.camera_model` (which ground truth and
calibration use in float64); this plugin evaluates the same formulas in Dr.Jit.

=====================  ======  ======================================================
Parameter              Unit    Meaning
=====================  ======  ======================================================
to_world               --      camera-local -> world (look-at: +z forward, +y up)
focal_length           mm      f (default 16)
f_number               --      N; 0 = pinhole (default 0)
focus_distance         mm      axial distance in focus; 0 or inf = infinity (default inf)
tilt                   deg     sensor tilt β about the sensor x axis (default 0)
pixel_pitch            µm      pixel pitch (default 5)
film, sampler          --      standard Mitsuba children (crop windows are honoured)
=====================  ======  ======================================================

The bench's sensor-electronics settings may also be given here so that a scene is one plain
Mitsuba XML file; they are not used for tracing, only collected into :attr:`electronics` and read
by :mod:`bench.model.sensor`: ``exposure_time_us``, ``quantum_efficiency``, ``full_well_e``,
``read_noise_e``, ``gain_counts_per_e``, ``black_level_counts``, ``bits``, ``speckle_contrast``,
``radiometric_f_number`` (used for a pinhole), ``auto_exposure`` (boolean: choose the exposure
from the rendered line, :mod:`bench.model.exposure`), and scan settings ``scan_step_mm``.
``exposure_time_us`` may also be the string ``auto`` (a ``<string>`` property, so that one scene
parameter covers both a fixed exposure and auto exposure).
"""

from __future__ import annotations

import math

import drjit as dr
import mitsuba as mi
import numpy as np

from bench.model.camera_model import CameraModel, image_distance

#: Bench-only properties (name -> (type, default)); read here so Mitsuba finds them referenced.
ELECTRONICS = {
    "exposure_time_us": (float, 1000.0),
    "quantum_efficiency": (float, 0.6),
    "full_well_e": (float, 10000.0),
    "read_noise_e": (float, 5.0),
    "gain_counts_per_e": (float, 0.0),  # 0 = full scale at full well
    "black_level_counts": (float, 0.0),
    "bits": (int, 8),
    "speckle_contrast": (float, 0.0),
    "radiometric_f_number": (float, 8.0),
    "scan_step_mm": (float, 0.5),
    # True: exposure_time_us is chosen per frame by bench.model.exposure (line peaks at 90 %).
    "auto_exposure": (bool, False),
}


def _number(props, name: str, default: float, *, minimum: float | None = None) -> float:
    value = float(props.get(name, default))
    if math.isnan(value) or (minimum is not None and value < minimum):
        raise ValueError(f"scheimpflug: parameter '{name}' must be >= {minimum}, got {value}")
    return value


class ScheimpflugSensor(mi.Sensor):
    """Tilted-image-plane thin-lens camera (parameter table in the module docstring)."""

    def __init__(self, props: mi.Properties):
        mi.Sensor.__init__(self, props)
        self.focal_length = _number(props, "focal_length", 16.0, minimum=1e-6)
        self.f_number = _number(props, "f_number", 0.0, minimum=0.0)
        focus = _number(props, "focus_distance", math.inf, minimum=0.0)
        self.focus_distance = math.inf if focus == 0 else focus
        self.tilt_deg = _number(props, "tilt", 0.0)
        if abs(self.tilt_deg) >= 45:
            raise ValueError(f"scheimpflug: parameter 'tilt' must be within ±45 deg, got {self.tilt_deg}")
        self.pixel_pitch_um = _number(props, "pixel_pitch", 5.0, minimum=1e-6)
        try:
            self.image_distance = image_distance(self.focal_length, self.focus_distance)
        except ValueError as exc:
            raise ValueError(f"scheimpflug: {exc}") from None
        self.electronics = {}
        for name, (kind, default) in ELECTRONICS.items():
            if name in props:
                self.electronics[name] = kind(props.get(name)) if name != "exposure_time_us" else 0.0
            else:
                self.electronics[name] = default
        if "exposure_time_us" in props:
            self._exposure(props.get("exposure_time_us"), ELECTRONICS["exposure_time_us"][1])
        self.m_needs_sample_3 = self.f_number > 0

    def _exposure(self, value, default: float) -> None:
        """``exposure_time_us`` is microseconds or the word ``auto`` (the same as
        ``auto_exposure`` true: one scene parameter covers both, so ``--set`` can switch)."""
        if isinstance(value, str) and value.strip().lower() == "auto":
            self.electronics["exposure_time_us"] = default
            self.electronics["auto_exposure"] = True
            return
        try:
            self.electronics["exposure_time_us"] = float(value)
        except (TypeError, ValueError):
            raise ValueError(
                f"scheimpflug: parameter 'exposure_time_us' must be 'auto' or microseconds, got {value!r}"
            ) from None

    def camera_model(self) -> CameraModel:
        """The float64 geometry twin used by ground truth and calibration."""
        size = self.film().size()
        matrix = np.array(self.m_to_world.matrix, dtype=np.float64).reshape(4, 4)
        return CameraModel(
            to_world=matrix,
            focal_length=self.focal_length,
            f_number=self.f_number,
            focus_distance=self.focus_distance,
            tilt_deg=self.tilt_deg,
            pixel_pitch_um=self.pixel_pitch_um,
            width=int(size[0]),
            height=int(size[1]),
        )

    def band_sensor(self, row0: int, row1: int):
        """A copy of this camera whose film renders only rows [row0, row1) (full width).

        Used to render the laser band at high spp without tracing the rest of the frame.
        Returns None when the film or sampler is not one the bench knows how to copy.
        """
        film = self.film()
        samplers = {
            "IndependentSampler": "independent",
            "StratifiedSampler": "stratified",
            "MultijitterSampler": "multijitter",
            "LowDiscrepancySampler": "ldsampler",
            "OrthogonalSampler": "orthogonal",
        }
        sampler = samplers.get(self.sampler().class_name())
        if sampler is None or film.rfilter().class_name() != "BoxFilter":
            return None
        width, height = (int(v) for v in film.size())
        mono = mi.variant().endswith("mono") or "_mono_" in mi.variant()
        return mi.load_dict(
            {
                "type": "scheimpflug",
                "to_world": mi.ScalarTransform4f(self.camera_model().to_world),
                "focal_length": self.focal_length,
                "f_number": self.f_number,
                "focus_distance": 0.0 if math.isinf(self.focus_distance) else self.focus_distance,
                "tilt": self.tilt_deg,
                "pixel_pitch": self.pixel_pitch_um,
                "film": {
                    "type": "hdrfilm",
                    "width": width,
                    "height": height,
                    "rfilter": {"type": "box"},
                    "pixel_format": "luminance" if mono else "rgb",
                    "crop_offset_x": 0,
                    "crop_offset_y": int(row0),
                    "crop_width": width,
                    "crop_height": int(row1 - row0),
                },
                "sampler": {"type": sampler, "sample_count": self.sampler().sample_count()},
            }
        )

    def _local_ray(self, sample2, sample3):
        film = self.film()
        size = mi.ScalarVector2f(film.size())
        offset = mi.ScalarVector2f(film.crop_offset())
        crop = mi.ScalarVector2f(film.crop_size())
        # sample2 is relative to the crop window; map it to the full film.
        u = (offset.x + sample2.x * crop.x) / size.x
        v = (offset.y + sample2.y * crop.y) / size.y
        pitch = self.pixel_pitch_um * 1e-3
        xs = (u - 0.5) * (size.x * pitch)
        ys = (v - 0.5) * (size.y * pitch)
        beta = math.radians(self.tilt_deg)
        p = mi.Vector3f(xs, ys * math.cos(beta), -self.image_distance + ys * math.sin(beta))
        if self.f_number > 0:
            radius = self.focal_length / (2 * self.f_number)
            disk = mi.warp.square_to_uniform_disk_concentric(sample3) * radius
            lens = mi.Point3f(disk.x, disk.y, 0.0)
        else:
            lens = mi.Point3f(0.0, 0.0, 0.0)
        d_in = lens - p
        slope_x = d_in.x / d_in.z - lens.x / self.focal_length
        slope_y = d_in.y / d_in.z - lens.y / self.focal_length
        return lens, dr.normalize(mi.Vector3f(slope_x, slope_y, 1.0))

    def sample_ray(self, time, sample1, sample2, sample3, active=True):
        origin, direction = self._local_ray(sample2, sample3)
        ray = mi.Ray3f(self.m_to_world @ origin, self.m_to_world @ direction, time)
        return ray, mi.Spectrum(1.0)

    def sample_ray_differential(self, time, sample1, sample2, sample3, active=True):
        ray, weight = self.sample_ray(time, sample1, sample2, sample3, active)
        return mi.RayDifferential3f(ray), weight

    def bbox(self):
        return mi.ScalarBoundingBox3f(self.m_to_world @ mi.ScalarPoint3f(0, 0, 0))

    def traverse(self, cb):
        pass

    def to_string(self):
        return (
            f"ScheimpflugSensor[f={self.focal_length} mm, N={self.f_number}, focus={self.focus_distance} mm, "
            f"tilt={self.tilt_deg} deg, pitch={self.pixel_pitch_um} um]"
        )


def register() -> None:
    mi.register_sensor("scheimpflug", lambda props: ScheimpflugSensor(props))
