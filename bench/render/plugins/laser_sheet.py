"""``laser_sheet``: a cylindrical-lens line laser as a Mitsuba 3 emitter.

A Gaussian beam spread by a cylindrical lens into a fan. In the emitter's local frame the laser
emits along +z from a virtual origin, the fan spreads in the local x-z plane and the sheet normal
is local y. Across the sheet the irradiance is Gaussian, ``E ∝ exp(-2 y² / w(ρ)²)``, where the 1/e²
half-thickness grows from the waist like a Gaussian beam,
``w(ρ) = w0 · sqrt(1 + ((ρ - z_w) / z_R)²)`` with Rayleigh range ``z_R = π w0² / λ`` and ρ the
distance from the origin within the fan plane. Along the fan the power is uniform per unit angle
(``P / Θ`` W/rad); outside the fan the irradiance is zero.

Irradiance on a surface facing the beam at distance ρ (W/mm²):

    E⊥(ρ, y) = P / (Θ ρ) · sqrt(2/π) / w(ρ) · exp(-2 y² / w(ρ)²)

so that ∫ E⊥ dy = P / (Θ ρ) (the power per unit length along the line). The BSDF evaluation adds
the cosine foreshortening of the receiving surface.

=================  ======  ==========================================================
Parameter          Unit    Meaning
=================  ======  ==========================================================
to_world           --      local -> world transform (emit along +z, sheet normal +y)
power              W       total optical power in the fan (default 0.01)
fan_angle          deg     full fan angle Θ, 0 < Θ < 180 (default 60)
waist              mm      1/e² half-thickness w0 at the waist (default 1.0)
waist_distance     mm      distance of the waist from the origin (default 400)
wavelength         nm      vacuum wavelength λ (default 660)
=================  ======  ==========================================================

Scene units are millimetres. ``power`` is exposed through ``traverse`` as an opaque value, so
sweeps do not recompile kernels.
"""

from __future__ import annotations

import math

import drjit as dr
import mitsuba as mi
import numpy as np


def _positive(props, name: str, default: float) -> float:
    value = float(props.get(name, default))
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"laser_sheet: parameter '{name}' must be a positive number, got {value}")
    return value


class LaserSheet(mi.Emitter):
    """Line laser (see module docstring for the parameter table)."""

    def __init__(self, props: mi.Properties):
        mi.Emitter.__init__(self, props)
        if "to_world" in props:
            self.matrix = np.array(props.get("to_world").matrix, dtype=np.float64).reshape(4, 4)
        else:
            self.matrix = np.eye(4)
        # Both directions built in float64 so points far from the origin keep their precision.
        self.to_world = mi.AffineTransform4f(mi.ScalarMatrix4f(self.matrix))
        self.to_local = mi.AffineTransform4f(mi.ScalarMatrix4f(np.linalg.inv(self.matrix)))
        self.power = mi.Float(_positive(props, "power", 0.01))
        self.fan_angle_deg = _positive(props, "fan_angle", 60.0)
        if self.fan_angle_deg >= 180:
            raise ValueError(
                f"laser_sheet: parameter 'fan_angle' must be < 180 deg, got {self.fan_angle_deg}"
            )
        self.waist = _positive(props, "waist", 1.0)
        self.waist_distance = float(props.get("waist_distance", 400.0))
        if not math.isfinite(self.waist_distance):
            raise ValueError(
                f"laser_sheet: parameter 'waist_distance' must be finite, got {self.waist_distance}"
            )
        self.wavelength_nm = _positive(props, "wavelength", 660.0)
        dr.make_opaque(self.power)
        self.m_flags = mi.EmitterFlags.DeltaPosition

    # -- geometry helpers shared with ground truth (bench.render.truth) ---------------------------------
    @property
    def rayleigh_range(self) -> float:
        """z_R = π w0² / λ in mm."""
        return math.pi * self.waist**2 / (self.wavelength_nm * 1e-6)

    def geometry(self) -> dict:
        """Float64 description for ground truth: world matrix, fan angle, waist (mm, deg)."""
        return {
            "to_world": self.matrix.copy(),
            "fan_angle_deg": self.fan_angle_deg,
            "waist_mm": self.waist,
            "waist_distance_mm": self.waist_distance,
            "wavelength_nm": self.wavelength_nm,
            "power_w": float(self.power[0]),
        }

    # -- Mitsuba interface -----------------------------------------------------------------------
    def irradiance(self, p_local: mi.Point3f) -> mi.Float:
        """E⊥ (W/mm²) at local points: Gaussian across the sheet, 1/ρ along the fan, 0 outside."""
        rho = dr.sqrt(dr.square(p_local.x) + dr.square(p_local.z))
        half_fan = math.radians(self.fan_angle_deg) / 2
        inside = (p_local.z > 0) & (dr.abs(p_local.x) <= p_local.z * math.tan(half_fan))
        w = self.waist * dr.sqrt(1 + dr.square((rho - self.waist_distance) / self.rayleigh_range))
        density = self.power / (math.radians(self.fan_angle_deg) * rho)
        gauss = math.sqrt(2 / math.pi) / w * dr.exp(-2 * dr.square(p_local.y) / dr.square(w))
        return dr.select(inside & (rho > 0), density * gauss, 0.0)

    def sample_direction(self, it, sample, active=True):
        origin = self.to_world @ mi.Point3f(0, 0, 0)
        to_light = origin - it.p
        dist = dr.norm(to_light)
        ds = dr.zeros(mi.DirectionSample3f)
        ds.p = origin
        ds.n = self.to_world @ mi.Normal3f(0, 0, 1)
        ds.uv = mi.Point2f(0, 0)
        ds.time = it.time
        ds.pdf = mi.Float(1.0)
        ds.delta = mi.Bool(True)
        ds.d = to_light / dist
        ds.dist = dist
        ds.emitter = mi.EmitterPtr(self)
        p_local = self.to_local @ it.p
        value = dr.select(active, self.irradiance(p_local), 0.0)
        return ds, mi.Spectrum(value)

    def pdf_direction(self, it, ds, active=True):
        return mi.Float(0.0)

    def eval_direction(self, it, ds, active=True):
        p_local = self.to_local @ it.p
        return mi.Spectrum(dr.select(active, self.irradiance(p_local), 0.0))

    def eval(self, si, active=True):
        return mi.Spectrum(0.0)

    def sample_ray(self, time, sample1, sample2, sample3, active=True):
        # Light tracing is not used by the bench's integrator: report a zero-weight ray.
        ray = mi.Ray3f(self.to_world @ mi.Point3f(0, 0, 0), self.to_world @ mi.Vector3f(0, 0, 1), time)
        return ray, mi.Spectrum(0.0)

    def sample_position(self, time, sample, active=True):
        ps = dr.zeros(mi.PositionSample3f)
        ps.p = self.to_world @ mi.Point3f(0, 0, 0)
        ps.time = time
        ps.pdf = mi.Float(1.0)
        ps.delta = mi.Bool(True)
        return ps, mi.Spectrum(1.0)

    def sample_wavelengths(self, si, sample, active=True):
        return mi.Spectrum(self.wavelength_nm), mi.Spectrum(1.0)

    def bbox(self):
        return mi.ScalarBoundingBox3f(mi.ScalarPoint3f(self.matrix[:3, 3]))

    def traverse(self, cb):
        cb.put("power", self.power, mi.ParamFlags.NonDifferentiable)

    def parameters_changed(self, keys):
        if "power" in keys:
            dr.make_opaque(self.power)

    def to_string(self):
        return (
            f"LaserSheet[power={self.power}, fan_angle={self.fan_angle_deg} deg, waist={self.waist} mm, "
            f"waist_distance={self.waist_distance} mm, wavelength={self.wavelength_nm} nm]"
        )


def register() -> None:
    mi.register_emitter("laser_sheet", lambda props: LaserSheet(props))
