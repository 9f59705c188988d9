"""Point-to-triangle distance for many candidate pairs, compiled with numba.

Ericson, Real-Time Collision Detection (2005), 5.1.5: the closest point of a triangle is found
from the barycentric region of the point's projection. numba, because numpy's masked form of it
(trimesh's ``triangles.closest_point``) took 40 s for one scan's 10^6 candidate pairs. Kept in its
own module so that importing the scan pipeline does not import numba, and so that numba can cache
the compiled kernel on disk (it cannot cache functions defined inside functions).
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def dot(ux, uy, uz, vx, vy, vz):  # pragma: no cover - compiled
    return ux * vx + uy * vy + uz * vz


@numba.njit(cache=True, nogil=True)
def pair_distances(triangles, points, tri, pt):  # pragma: no cover - compiled
    """(M,) distance (mm) of ``points[pt[i]]`` (N, 3) to ``triangles[tri[i]]`` (T, 3, 3)."""
    out = np.empty(tri.shape[0])
    for i in range(tri.shape[0]):
        t = triangles[tri[i]]
        q = points[pt[i]]
        ax, ay, az = t[0, 0], t[0, 1], t[0, 2]
        abx, aby, abz = t[1, 0] - ax, t[1, 1] - ay, t[1, 2] - az
        acx, acy, acz = t[2, 0] - ax, t[2, 1] - ay, t[2, 2] - az
        apx, apy, apz = q[0] - ax, q[1] - ay, q[2] - az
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
        out[i] = np.sqrt(ex * ex + ey * ey + ez * ez)
    return out
