"""Point-to-triangle distances, compiled with numba when it is installed.

Ericson, Real-Time Collision Detection (2005), 5.1.5: the closest point of a triangle is found
from the barycentric region of the point's projection. numba, because numpy's masked form of it
(trimesh's ``triangles.closest_point``) took 40 s for one scan's 10^6 candidate pairs. Kept in its
own module so that importing the scan pipeline does not import numba, and so that numba can cache
the compiled kernel on disk (it cannot cache functions defined inside functions).
"""

from __future__ import annotations

import math

import numpy as np

try:  # numba is an optional accelerator (the `fast` extra)
    import numba

    compiled = numba.njit(cache=True, nogil=True)
except ImportError:  # pragma: no cover - exercised only where numba is absent

    def compiled(function):
        """Without numba the same loops run as plain Python: exact, only slower (the node
        pruning of :func:`nearest_distances` keeps a scan's frames to a few ms each)."""
        return function


@compiled
def dot(ux, uy, uz, vx, vy, vz):  # pragma: no cover - compiled
    return ux * vx + uy * vy + uz * vz


@compiled
def point_triangle_distance(t, qx, qy, qz):  # pragma: no cover - compiled
    """Distance (mm) of the point (qx, qy, qz) to the triangle ``t`` (3, 3)."""
    ax, ay, az = t[0, 0], t[0, 1], t[0, 2]
    abx, aby, abz = t[1, 0] - ax, t[1, 1] - ay, t[1, 2] - az
    acx, acy, acz = t[2, 0] - ax, t[2, 1] - ay, t[2, 2] - az
    apx, apy, apz = qx - ax, qy - ay, qz - az
    d1 = dot(abx, aby, abz, apx, apy, apz)
    d2 = dot(acx, acy, acz, apx, apy, apz)
    bpx, bpy, bpz = apx - abx, apy - aby, apz - abz
    d3 = dot(abx, aby, abz, bpx, bpy, bpz)
    d4 = dot(acx, acy, acz, bpx, bpy, bpz)
    cpx, cpy, cpz = apx - acx, apy - acy, apz - acz
    d5 = dot(abx, aby, abz, cpx, cpy, cpz)
    d6 = dot(acx, acy, acz, cpx, cpy, cpz)
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4
    # (u, v): the closest point is a + u ab + v ac.
    if d1 <= 0.0 and d2 <= 0.0:
        u, v = 0.0, 0.0
    elif d3 >= 0.0 and d4 <= d3:
        u, v = 1.0, 0.0
    elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        u, v = d1 / (d1 - d3), 0.0
    elif d6 >= 0.0 and d5 <= d6:
        u, v = 0.0, 1.0
    elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        u, v = 0.0, d2 / (d2 - d6)
    elif va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        u, v = 1.0 - w, w
    else:
        denom = 1.0 / (va + vb + vc)
        u, v = vb * denom, vc * denom
    ex = apx - u * abx - v * acx
    ey = apy - u * aby - v * acy
    ez = apz - u * abz - v * acz
    return math.sqrt(ex * ex + ey * ey + ez * ez)


@compiled
def box_distance(lo, hi, qx, qy, qz):  # pragma: no cover - compiled
    """Distance (mm) of the point to the axis-aligned box [lo, hi]: a lower bound of its distance
    to anything inside the box."""
    dx = max(lo[0] - qx, 0.0, qx - hi[0])
    dy = max(lo[1] - qy, 0.0, qy - hi[1])
    dz = max(lo[2] - qz, 0.0, qz - hi[2])
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@compiled
def pair_distances(triangles, points, tri, pt):  # pragma: no cover - compiled
    """(M,) distance (mm) of ``points[pt[i]]`` (N, 3) to ``triangles[tri[i]]`` (T, 3, 3)."""
    out = np.empty(tri.shape[0])
    for i in range(tri.shape[0]):
        q = points[pt[i]]
        out[i] = point_triangle_distance(triangles[tri[i]], q[0], q[1], q[2])
    return out


@compiled
def nearest_distances(triangles, lo, hi, chunk_lo, chunk_hi, chunk_size, points, bound):  # pragma: no cover
    """(N,) exact distance (mm) of each point to the nearest of ``triangles`` (T, 3, 3).

    ``lo``/``hi`` (T, 3) are the triangles' bounding boxes; triangles ``k * chunk_size`` up to the
    next chunk share the box ``chunk_lo[k]``/``chunk_hi[k]``. ``bound`` (N,) is an upper bound per
    point (the distance to any one triangle). A chunk or triangle whose box is no nearer than the
    best distance so far cannot hold a nearer point, so it is skipped: the result is exact.
    """
    n_tri = triangles.shape[0]
    out = np.empty(points.shape[0])
    for i in range(points.shape[0]):
        qx, qy, qz = points[i, 0], points[i, 1], points[i, 2]
        best = bound[i]
        for k in range(chunk_lo.shape[0]):
            if box_distance(chunk_lo[k], chunk_hi[k], qx, qy, qz) >= best:
                continue
            for j in range(k * chunk_size, min((k + 1) * chunk_size, n_tri)):
                if box_distance(lo[j], hi[j], qx, qy, qz) >= best:
                    continue
                d = point_triangle_distance(triangles[j], qx, qy, qz)
                if d < best:
                    best = d
        out[i] = best
    return out
