"""Scheimpflug thin-lens camera geometry in float64 numpy (no Mitsuba).

The ``scheimpflug`` sensor plugin traces rays with exactly these formulas in Dr.Jit; ground truth,
calibration and scene helpers use this module. Camera-local frame as in Mitsuba: lens centre at
the origin, optical axis +z, local +x to the image's left, +y up.

Sensor point of image position (u, v) ∈ [0, 1]² (u to the right, v down), with
``xs = (u - ½)·W·p`` and ``ys = (v - ½)·H·p`` (p the pixel pitch in mm)::

    P = (xs, ys·cos β, -s_i + ys·sin β)

i.e. the image plane passes through the axis at the image distance ``s_i`` and is tilted by β about
the sensor x axis. ``s_i`` follows the thin-lens equation for the focus distance ``s_o`` measured
along the axis: ``1/s_i = 1/f - 1/s_o`` (focus at infinity: ``s_i = f``). A ray leaving P through
lens point L (z = 0) is bent paraxially: slope_out = (L - P)_xy / (L - P)_z - L_xy / f.

Pixel coordinates: pixel centres at integers, ``col = u·W - ½``, ``row = v·H - ½``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np


@dataclasses.dataclass(frozen=True)
class CameraModel:
    """Geometry of a Scheimpflug thin-lens camera.

    Attributes
    ----------
    to_world : (4, 4) float64
        Camera-local -> world transform (mm).
    focal_length : float
        f in mm.
    f_number : float
        N; 0 means a pinhole.
    focus_distance : float
        Axial object distance in focus (mm); ``math.inf`` for infinity.
    tilt_deg : float
        Sensor tilt β about the sensor x axis (deg).
    pixel_pitch_um : float
        Pixel pitch (µm).
    width, height : int
        Full film size in px.
    """

    to_world: np.ndarray
    focal_length: float
    f_number: float
    focus_distance: float
    tilt_deg: float
    pixel_pitch_um: float
    width: int
    height: int

    @property
    def image_distance(self) -> float:
        """s_i (mm) from the thin-lens equation."""
        return image_distance(self.focal_length, self.focus_distance)

    @property
    def pitch_mm(self) -> float:
        return self.pixel_pitch_um * 1e-3

    @property
    def aperture_radius(self) -> float:
        """Lens aperture radius f / (2N) in mm (0 for a pinhole)."""
        return 0.0 if self.f_number == 0 else self.focal_length / (2 * self.f_number)

    def sensor_points(self, cols, rows) -> np.ndarray:
        """(..., 3) camera-local sensor positions of image points (px, centres at integers)."""
        cols = np.asarray(cols, dtype=np.float64)
        rows = np.asarray(rows, dtype=np.float64)
        xs = (cols + 0.5 - self.width / 2) * self.pitch_mm
        ys = (rows + 0.5 - self.height / 2) * self.pitch_mm
        beta = math.radians(self.tilt_deg)
        return np.stack(
            np.broadcast_arrays(xs, ys * math.cos(beta), -self.image_distance + ys * math.sin(beta)), -1
        )

    def chief_rays(self, cols, rows) -> tuple[np.ndarray, np.ndarray]:
        """World-space chief rays (origin (3,), unit directions (..., 3)) of image points."""
        p = self.sensor_points(cols, rows)
        d_local = -p / np.linalg.norm(p, axis=-1, keepdims=True)
        R = self.to_world[:3, :3]
        d = d_local @ R.T
        return self.to_world[:3, 3].copy(), d / np.linalg.norm(d, axis=-1, keepdims=True)

    def chief_row_on_planes(self, cols, point_a, normal_a, point_b, normal_b) -> np.ndarray:
        """Row (px) at which column ``cols``' chief ray meets the line where two planes cross.

        The chief ray's direction is affine in the sensor's ``ys`` (``-P`` above, turned to the
        world), so the ray point on plane a lies on plane b for one ``ys``, in closed form. The
        truth uses it to step from a hit triangle straight to its crossing with the laser plane.

        Parameters
        ----------
        cols : (N,) px (fractional columns allowed)
        point_a, normal_a, point_b, normal_b : (N, 3) or (3,) world mm: a point and a normal of
            each plane (normals need not be unit length).

        Returns
        -------
        (N,) float64 rows; NaN where the ray runs parallel to the line or meets it behind the lens.
        """
        R = self.to_world[:3, :3]
        eye = self.to_world[:3, 3]
        beta = math.radians(self.tilt_deg)
        # World direction (unnormalised) -P = A + ys * B; A is -P at ys = 0 (the middle row).
        A = -self.sensor_points(cols, self.height / 2 - 0.5) @ R.T
        B = R @ np.array([0.0, -math.cos(beta), -math.sin(beta)])
        na, nb = np.asarray(normal_a, dtype=np.float64), np.asarray(normal_b, dtype=np.float64)
        k = np.sum(na * (np.asarray(point_a, dtype=np.float64) - eye), axis=-1)  # n_a·(p_a - o)
        dist = np.sum(nb * (eye - np.asarray(point_b, dtype=np.float64)), axis=-1)  # n_b·(o - p_b)
        na_a, na_b = np.sum(na * A, axis=-1), np.sum(na * B, axis=-1)
        nb_a, nb_b = np.sum(nb * A, axis=-1), np.sum(nb * B, axis=-1)
        with np.errstate(divide="ignore", invalid="ignore"):
            ys = -(dist * na_a + k * nb_a) / (dist * na_b + k * nb_b)
            # In front of the lens: the ray parameter k / (n_a·u) must be positive.
            ahead = k / (na_a + ys * na_b) > 0
        rows = ys / self.pitch_mm + self.height / 2 - 0.5
        return np.where(np.isfinite(rows) & ahead, rows, np.nan)

    def project(self, points_world) -> tuple[np.ndarray, np.ndarray]:
        """Chief-ray image (col, row) in px of world points (..., 3); NaN behind the lens."""
        pts = np.asarray(points_world, dtype=np.float64)
        inv = np.linalg.inv(self.to_world)
        q = pts @ inv[:3, :3].T + inv[:3, 3]
        beta = math.radians(self.tilt_deg)
        # The sensor point is P = -t·q for t > 0 with P on the tilted plane:
        # -t q_z = -s_i + ys sin β and -t q_y = ys cos β  =>  t = s_i / (q_z - q_y tan β).
        denom = q[..., 2] - q[..., 1] * math.tan(beta)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(denom > 0, self.image_distance / denom, np.nan)
        xs = -t * q[..., 0]
        ys = -t * q[..., 1] / math.cos(beta)
        cols = xs / self.pitch_mm + self.width / 2 - 0.5
        rows = ys / self.pitch_mm + self.height / 2 - 0.5
        return cols, rows

    @property
    def magnification(self) -> float:
        """Lateral magnification s_i / s_o on the axis (0 for focus at infinity)."""
        return 0.0 if math.isinf(self.focus_distance) else self.image_distance / self.focus_distance


def image_distance(focal_length: float, focus_distance: float) -> float:
    """Thin-lens image distance s_i = f·s_o / (s_o - f) in mm (f for focus at infinity)."""
    if math.isinf(focus_distance):
        return focal_length
    if focus_distance <= focal_length:
        raise ValueError(f"focus_distance ({focus_distance} mm) must exceed focal_length ({focal_length} mm)")
    return focal_length * focus_distance / (focus_distance - focal_length)


def look_at(origin, target, up) -> np.ndarray:
    """Mitsuba's look-at convention: local +z toward the target, +x = up × z (left), +y up."""
    origin, target, up = (np.asarray(v, dtype=np.float64) for v in (origin, target, up))
    z = target - origin
    z /= np.linalg.norm(z)
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, y, z, origin
    return m


def scheimpflug_setup(
    to_world: np.ndarray, focal_length: float, plane_point, plane_normal
) -> tuple[float, float]:
    """Focus distance (mm) and sensor tilt (deg) that put a plane entirely in focus.

    The focus distance is the axial distance from the lens to the plane; the tilt follows from
    imaging two points of the plane's trace in the camera's y-z plane through the thin lens, which
    is equivalent to tan β = (s_i / s_o)·tan α with α the plane's tilt to the lens plane.

    Parameters
    ----------
    to_world : (4, 4) camera-local -> world transform.
    focal_length : f in mm.
    plane_point, plane_normal : a point on the plane and its normal (world, mm).
    """
    inv = np.linalg.inv(to_world)
    p = inv[:3, :3] @ np.asarray(plane_point, float) + inv[:3, 3]
    n = inv[:3, :3] @ np.asarray(plane_normal, float)
    if abs(n[2]) < 1e-12:
        raise ValueError("the plane contains the optical axis: it cannot be brought into focus")
    so = float(np.dot(n, p) / n[2])
    if so <= focal_length:
        raise ValueError(f"the plane meets the optical axis at {so:.1f} mm, inside the focal length")
    # The plane's trace in the camera's y-z plane (x = 0): points (0, y, z) with n_y y + n_z z = n·p.
    ys = np.array([-0.1 * so, 0.1 * so])
    zs = (np.dot(n, p) - n[1] * ys) / n[2]
    img = [-np.array([y, z]) * focal_length / (z - focal_length) for y, z in zip(ys, zs, strict=True)]
    dy, dz = img[1] - img[0]
    # Sensor plane direction in (y, z) is (cos β, sin β).
    beta = math.degrees(math.atan2(dz, dy))
    if beta > 90:
        beta -= 180
    elif beta < -90:
        beta += 180
    return so, beta
