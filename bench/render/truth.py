"""Ground truth by ray casting: where the laser line truly crosses each image column.

The true line is the chief-ray image of the curve where the laser sheet's centre plane meets the
surfaces. Per column the camera's chief rays are cast down every row; the line crosses the column
where the first surface hit changes side of the laser plane. Each such bracket is refined by
false position (Illinois variant) on the row, re-intersecting the chief ray in float64 with the
plane of the hit facet, so the row is exact to far below 1e-3 px (float32 hit positions are
only used to pick the facet). Brackets across a depth discontinuity (an occlusion edge) do not
converge to the plane and are dropped.

Each crossing is then ``valid`` if the laser reaches it (inside the fan, shadow ray unblocked),
``laser_shadow`` otherwise. Laser-lit points hidden from the camera are found from the laser's
side (fan rays, then a visibility ray to the lens centre) and reported as ``camera_occluded`` in
columns with no valid crossing. Columns with neither are ``no_target``. Columns where the sheet's
1/e² width straddles a depth discontinuity are then marked ``edge`` (:mod:`bench.render.step_edges`).

Validity is judged over the pixel's width, not at its centre alone: a column next to a valid one
whose centre is shadowed or occluded is sampled across its width, and is valid if part of it sees
the lit line (the pixel records that light and extractors report it; see :func:`_edge_columns`).

Heights are world z of the crossing point (the belt top is z = 0 in every bench scene), mm.
"""

from __future__ import annotations

import math

import numpy as np

from bench.model.truthtable import TruthTable

#: A refined crossing must lie this close to the laser plane (mm) or it is an occlusion edge.
PLANE_TOLERANCE_MM = 1e-4
#: False-position iterations; the bracket is already one row wide (4 already agree to 2e-5 px
#: with a 0.37-row coarse step).
REFINE_ITERATIONS = 5
#: Further steps for brackets not yet within the plane tolerance (they then reach ~1e-6 mm).
EXTRA_ITERATIONS = 3
#: Fan rays per image column used to find camera-occluded lit points (the fan is wider than the
#: image, so only part of them land in it; 4 left some columns without any).
FAN_RAYS_PER_COLUMN = 16
#: Positions across a pixel's width at which a shadow or occlusion edge column is judged (the
#: smallest lit share it resolves is ~1/16 of the pixel, ~6 % of a line's light).
FOOTPRINT_SAMPLES = 8


def _rays(origins: np.ndarray, directions: np.ndarray):
    import mitsuba as mi

    o = np.ascontiguousarray(np.broadcast_to(origins, directions.shape).T, dtype=np.float32)
    d = np.ascontiguousarray(directions.T, dtype=np.float32)
    return mi.Ray3f(mi.Point3f(o), mi.Vector3f(d))


def _intersect(scene, origins: np.ndarray, directions: np.ndarray):
    """First hits: (valid (N,) bool, p (N,3) float64, n (N,3) float64 geometric normals)."""
    if len(directions) == 0:  # Dr.Jit cannot trace an empty wavefront
        return np.zeros(0, dtype=bool), np.zeros((0, 3)), np.zeros((0, 3))
    import drjit as dr

    si = scene.ray_intersect(_rays(origins, directions))
    valid, p, n = si.is_valid(), si.p, si.n
    dr.eval(valid, p, n)  # one kernel for all three (each read would launch its own)
    return valid.numpy().astype(bool), p.numpy().T.astype(np.float64), n.numpy().T.astype(np.float64)


def _coarse_signed_distance(scene, camera, plane, rows: np.ndarray) -> np.ndarray:
    """Signed distance (mm, float32 precision) to the laser plane of the first hit of every chief
    ray (rows x columns), NaN where the ray escapes. Traced and reduced in Dr.Jit, so only one
    float per ray comes back to numpy."""
    import drjit as dr
    import mitsuba as mi

    W = camera.width
    idx = dr.arange(mi.UInt32, len(rows) * W)
    col = mi.Float(idx % W)
    row = dr.gather(mi.Float, mi.Float(rows.astype(np.float32)), idx // W)
    pitch = camera.pitch_mm
    beta = math.radians(camera.tilt_deg)
    xs = (col + 0.5 - W / 2) * pitch
    ys = (row + 0.5 - camera.height / 2) * pitch
    local = mi.Vector3f(-xs, -ys * math.cos(beta), camera.image_distance - ys * math.sin(beta))
    to_world = mi.AffineTransform4f(mi.ScalarMatrix4f(camera.to_world))
    ray = mi.Ray3f(mi.Point3f(*map(float, camera.to_world[:3, 3])), dr.normalize(to_world @ local))
    si = scene.ray_intersect(ray)
    n = mi.Vector3f(*map(float, plane.normal))
    dist = dr.dot(si.p - mi.Point3f(*map(float, plane.origin)), n)
    valid = si.is_valid()
    dr.eval(valid, dist)
    return np.where(valid.numpy(), dist.numpy(), np.nan).reshape(len(rows), W)


def _occluded(scene, origins: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """True where the segment origin -> target is blocked (ends shortened by a relative epsilon)."""
    if len(targets) == 0:
        return np.zeros(0, dtype=bool)
    import mitsuba as mi

    delta = targets - origins
    dist = np.linalg.norm(delta, axis=1)
    d = delta / dist[:, None]
    eps = 1e-4 * np.maximum(dist, 1.0)
    ray = _rays(origins + d * eps[:, None], d)
    ray.maxt = mi.Float((dist - 2 * eps).astype(np.float32))
    return np.array(scene.ray_test(ray), dtype=bool)


class LaserPlane:
    """The centre plane of a ``laser_sheet`` and its fan (float64, world mm)."""

    def __init__(self, geometry: dict):
        m = np.asarray(geometry["to_world"], dtype=np.float64)
        self.origin = m[:3, 3]
        self.fan_axis, self.normal, self.axis = (m[:3, i] / np.linalg.norm(m[:3, i]) for i in range(3))
        self.half_fan = math.radians(geometry["fan_angle_deg"]) / 2

    def signed_distance(self, p: np.ndarray) -> np.ndarray:
        return (p - self.origin) @ self.normal

    def inside_fan(self, p: np.ndarray) -> np.ndarray:
        q = p - self.origin
        z, x = q @ self.axis, q @ self.fan_axis
        return (z > 0) & (np.abs(x) <= z * math.tan(self.half_fan) + 1e-9)

    def fan_directions(self, count: int) -> np.ndarray:
        angles = np.linspace(-self.half_fan, self.half_fan, count)
        return np.cos(angles)[:, None] * self.axis + np.sin(angles)[:, None] * self.fan_axis


def compute_truth(
    scene,
    camera,
    laser_geometry: dict,
    *,
    row_step: float = 1.0,
    step_edges: bool = True,
    row_range: tuple[float, float] | None = None,
) -> TruthTable:
    """Ray-cast ground truth of one frame.

    Parameters
    ----------
    scene : mitsuba.Scene
    camera : bench.model.camera_model.CameraModel
    laser_geometry : dict from ``LaserSheet.geometry()``.
    row_step : float
        Coarse sampling step down each column (px); brackets are refined afterwards.
    step_edges : bool
        Mark the columns where the sheet's width straddles a depth discontinuity ``edge``
        (:mod:`bench.render.step_edges`); False keeps the centre plane's states alone.
    row_range : (first, last) rows or None
        Rows known to hold every crossing (a scan's band over its whole travel); None computes
        them from the scene's surfaces (``_row_band``, ~60 ms on a 16k-triangle dome).

    Returns
    -------
    TruthTable with one entry per crossing, saturated all False (see :func:`mark_saturated`).
    """
    plane = LaserPlane(laser_geometry)
    W, H = camera.width, camera.height
    lo, hi = _row_band(scene, camera, plane) if row_range is None else row_range
    rows = np.arange(lo, hi + 1e-9, row_step)
    if len(rows) < 2:  # the sheet crosses no row of the view (a tiny film): no target anywhere
        return TruthTable(
            cols=np.arange(W, dtype=np.int64),
            rows=np.full(W, np.nan),
            height_mm=np.full(W, np.nan),
            state=np.full(W, "no_target", dtype=object),
            saturated=np.zeros(W, dtype=bool),
        )
    s = _coarse_signed_distance(scene, camera, plane, rows)  # (R, W)
    # Brackets: consecutive coarse samples of one column on opposite sides of the plane.
    sign_change = (np.sign(s[:-1]) * np.sign(s[1:]) < 0) | (s[:-1] == 0)
    bi, bc = np.nonzero(sign_change)
    r0, r1 = rows[bi], rows[bi + 1]
    s0, s1 = s[bi, bc], s[bi + 1, bc]
    cols = bc.astype(np.float64)
    found_row, found_p, found_s = _refine(scene, camera, plane, cols, r0, r1, s0, s1)
    keep = np.abs(found_s) < PLANE_TOLERANCE_MM
    cols_k, rows_k, p_k = bc[keep], found_row[keep], found_p[keep]
    # A bracket across an occluding edge can still hold a crossing on a strip of surface narrower
    # than one row (the belt just visible past a block's top edge): look again at sub-rows.
    more = _sub_row_crossings(scene, camera, plane, bc[~keep], r0[~keep], r1[~keep])
    if more[0].size:
        cols_k = np.concatenate([cols_k, more[0]])
        rows_k = np.concatenate([rows_k, more[1]])
        p_k = np.concatenate([p_k, more[2]])
    lit = plane.inside_fan(p_k) & ~_occluded(scene, p_k, np.broadcast_to(plane.origin, p_k.shape))
    states = np.where(lit, "valid", "laser_shadow")
    entries = [
        (int(c), float(r), float(pt[2]), str(st))
        for c, r, pt, st in zip(cols_k, rows_k, p_k, states, strict=True)
    ]

    seen_valid = set(int(c) for c in cols_k[lit])
    entries += _camera_occluded(scene, camera, plane, W, H, seen_valid)
    entries = _edge_columns(scene, camera, plane, entries, W)
    if step_edges:
        from bench.render.step_edges import edge_columns

        entries = _mark_step_edges(entries, edge_columns(scene, camera, plane, laser_geometry))
    have = {e[0] for e in entries}
    entries += [(c, math.nan, math.nan, "no_target") for c in range(W) if c not in have]
    entries.sort(key=lambda e: (e[0], -1 if math.isnan(e[1]) else e[1]))
    cols_a, rows_a, h_a, st_a = zip(*entries, strict=True)
    return TruthTable(
        cols=np.asarray(cols_a, dtype=np.int64),
        rows=np.asarray(rows_a, dtype=np.float64),
        height_mm=np.asarray(h_a, dtype=np.float64),
        state=np.asarray(st_a, dtype=object),
        saturated=np.zeros(len(entries), dtype=bool),
    )


def _mark_step_edges(entries: list, edge: np.ndarray) -> list:
    """Crossings of step-edge columns become ``edge``: a valid one keeps its row and height, a hidden
    one (shadowed or occluded) keeps its row and loses its height (the centre plane sees no surface
    there). Columns with no crossing at all stay as they are."""
    out = []
    for c, r, h, st in entries:
        if edge[c] and st == "valid":
            out.append((c, r, h, "edge"))
        elif edge[c] and st in ("laser_shadow", "camera_occluded"):
            out.append((c, r, math.nan, "edge"))
        else:
            out.append((c, r, h, st))
    return out


def _one_sided(shape) -> bool:
    """True when the shape's BSDF reflects on its front side only (no ``twosided`` wrapper)."""
    import mitsuba as mi

    bsdf = shape.bsdf()
    return bsdf is not None and not mi.has_flag(bsdf.flags(), mi.BSDFFlags.BackSide)


def _surface_polytopes(scene, sweeps: dict[str, tuple[float, float]], eye: np.ndarray) -> list[np.ndarray]:
    """Convex pieces covering every surface the camera at ``eye`` can see lit: (N, k, 3) float64
    point sets, one per triangle of a mesh (k = 3) or the bounding box of any other shape (k = 8).
    Triangles of one-sided surfaces that face away from the camera reflect nothing toward it and
    are left out (the underside of the belt). A shape listed in ``sweeps`` (id -> (y0, y1) mm) is
    swept along +y over that travel: each piece then holds its points at both ends (the convex
    hull of the two contains every position in between)."""
    pieces = []
    for shape in scene.shapes():
        if hasattr(shape, "faces_buffer") and shape.face_count() > 0:
            v = np.array(shape.vertex_positions_buffer(), dtype=np.float64).reshape(-1, 3)
            f = np.array(shape.faces_buffer(), dtype=np.int64).reshape(-1, 3)
            pts = v[f]
            if _one_sided(shape):
                normal = np.cross(pts[:, 1] - pts[:, 0], pts[:, 2] - pts[:, 0])
                # Facing is the same all over a flat triangle, and a y-sweep keeps its normal;
                # test both ends of the sweep.
                y0, y1 = sweeps.get(shape.id(), (0.0, 0.0))
                facing = [
                    np.einsum("ij,ij->i", normal, eye - (pts[:, 0] + [0.0, y, 0.0])) > 0 for y in (y0, y1)
                ]
                pts = pts[facing[0] | facing[1]]
        else:
            box = shape.bbox()
            lo, hi = np.array(box.min, dtype=np.float64), np.array(box.max, dtype=np.float64)
            pts = np.array(
                [[[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]]
            )
        if shape.id() in sweeps:
            y0, y1 = sweeps[shape.id()]
            pts = np.concatenate([pts + [0.0, y0, 0.0], pts + [0.0, y1, 0.0]], axis=1)
        pieces.append(pts)
    return pieces


def _row_band(scene, camera, plane: LaserPlane, sweeps: dict | None = None) -> tuple[float, float]:
    """Rows that can show the laser plane: the image of its sections with the scene's surfaces.

    Every lit surface point lies on the plane inside one of the convex pieces of
    :func:`_surface_polytopes`; the plane's section of a piece is the convex hull of the points
    where it crosses the segments between the piece's points, so its image lies within their
    projected rows. Pieces whose section projects entirely left or right of the image are left
    out. Returns (first row, last row), continuous, with a 2-row margin; the full height if part
    of a section lies behind the lens.
    """
    full = (-0.5, camera.height - 0.5)
    lo, hi = math.inf, -math.inf
    for pts in _surface_polytopes(scene, sweeps or {}, camera.to_world[:3, 3]):
        if not len(pts):
            continue
        dist = plane.signed_distance(pts)  # (N, k)
        i, j = np.triu_indices(pts.shape[1], k=1)
        di, dj = dist[:, i], dist[:, j]
        crosses = (di * dj <= 0) & (di != dj)
        if not crosses.any():
            continue
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(crosses, di / (di - dj), np.nan)
        points = pts[:, i] + t[..., None] * (pts[:, j] - pts[:, i])  # (N, pairs, 3), NaN if none
        cols, rows = camera.project(points)
        if np.isnan(rows[crosses]).any():  # part of a section is behind the lens
            return full
        left = np.where(crosses, cols, -np.inf).max(axis=1) < -0.5
        right = np.where(crosses, cols, np.inf).min(axis=1) > camera.width - 0.5
        seen = crosses & ~(left | right)[:, None]
        if seen.any():
            lo, hi = min(lo, float(rows[seen].min())), max(hi, float(rows[seen].max()))
    if lo > hi:
        return full
    return max(full[0], math.floor(lo) - 2.0), min(full[1], math.ceil(hi) + 2.0)


#: Sub-rows per row where a coarse bracket spans an occluding edge (finds strips >= 1/16 row).
SUB_ROWS = 16


def _sub_row_crossings(scene, camera, plane: LaserPlane, cols, r0, r1):
    """Crossings inside coarse brackets that straddle a depth discontinuity.

    Each bracket [r0, r1] of column ``cols`` is sampled at :data:`SUB_ROWS` sub-rows; sign changes
    between consecutive sub-samples are refined like coarse brackets and kept where they converge
    to the plane. Returns (cols (K,) int64, rows (K,), points (K, 3)).
    """
    empty = (np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 3)))
    if not len(cols):
        return empty
    t = np.linspace(0.0, 1.0, SUB_ROWS + 1)
    rows = r0[:, None] + (r1 - r0)[:, None] * t[None, :]  # (B, S+1)
    sub_cols = np.repeat(cols.astype(np.float64), SUB_ROWS + 1)
    origin = camera.to_world[:3, 3]
    _, d = camera.chief_rays(sub_cols, rows.ravel())
    hit, p, _ = _intersect(scene, origin, d)
    s = np.where(hit, plane.signed_distance(p), np.nan).reshape(rows.shape)
    change = (np.sign(s[:, :-1]) * np.sign(s[:, 1:]) < 0) | (s[:, :-1] == 0)
    bi, si = np.nonzero(change)
    if not bi.size:
        return empty
    # A sub-bracket is 1/16 row wide: three false-position steps already converge.
    row, point, dist = _refine(
        scene,
        camera,
        plane,
        cols[bi].astype(np.float64),
        rows[bi, si],
        rows[bi, si + 1],
        s[bi, si],
        s[bi, si + 1],
        iterations=3,
    )
    ok = np.abs(dist) < PLANE_TOLERANCE_MM
    return cols[bi][ok].astype(np.int64), row[ok], point[ok]


def _refine(scene, camera, plane: LaserPlane, cols, r0, r1, s0, s1, iterations: int = REFINE_ITERATIONS):
    """Illinois false position on the row for every bracket; returns (row, point, distance).

    Every bracket takes ``iterations`` steps; those still farther than :data:`PLANE_TOLERANCE_MM`
    from the plane then take up to :data:`EXTRA_ITERATIONS` more (a curved facetted surface seen
    at a grazing angle converges slowly; a bracket across an occlusion edge never does).
    """
    origin = camera.to_world[:3, 3]
    n_brackets = len(cols)
    r0, r1, s0, s1 = (np.array(a, dtype=np.float64) for a in (r0, r1, s0, s1))
    row = (r0 + r1) / 2
    point = np.zeros((n_brackets, 3))
    dist = np.full(n_brackets, np.inf)
    last_side = np.zeros(n_brackets)
    active = np.arange(n_brackets)
    for step in range(iterations + EXTRA_ITERATIONS):
        if step >= iterations:
            active = active[~(np.abs(dist[active]) < PLANE_TOLERANCE_MM)]
            if not active.size:
                break
        a0, a1, b0, b1 = r0[active], r1[active], s0[active], s1[active]
        with np.errstate(divide="ignore", invalid="ignore"):
            guess = np.where(b1 != b0, a1 - b1 * (a1 - a0) / (b1 - b0), (a0 + a1) / 2)
        guess = np.clip(guess, np.minimum(a0, a1), np.maximum(a0, a1))
        _, d = camera.chief_rays(cols[active], guess)
        valid, p, n = _intersect(scene, origin, d)
        # Re-intersect in float64 with the plane of the hit facet.
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.einsum("ij,ij->i", p - origin, n) / np.einsum("ij,ij->i", d, n)
        exact = np.where(valid[:, None], origin + t[:, None] * d, np.nan)
        found = np.where(valid, plane.signed_distance(exact), np.nan)
        left = np.sign(found) == np.sign(b0)
        side = last_side[active]
        # Illinois: halve the retained end's value when the same side is kept twice in a row.
        s1[active] = np.where(left, np.where(side == 1, b1 / 2, b1), found)
        r1[active] = np.where(left, a1, guess)
        s0[active] = np.where(left, found, np.where(side == -1, b0 / 2, b0))
        r0[active] = np.where(left, guess, a0)
        last_side[active] = np.where(left, 1, -1)
        row[active], point[active], dist[active] = guess, exact, found
    return row, point, dist


def _edge_columns(scene, camera, plane: LaserPlane, entries: list, W: int) -> list:
    """Columns a shadow or occlusion edge runs through, judged over the pixel's width.

    A column whose centre sees no lit line but which borders a column that does is sampled at
    :data:`FOOTPRINT_SAMPLES` positions across its width. Where any of them sees the lit line the
    pixel does record laser light (a real sensor sees it, and extractors report it), so the column
    gets a ``valid`` crossing at the mean row and height of the lit samples, replacing the
    centre's hidden crossing of the same line (within one row).
    """
    valid_rows: dict[int, list[float]] = {}
    hidden: dict[int, list[int]] = {}
    for i, (c, r, _, st) in enumerate(entries):
        if st == "valid":
            valid_rows.setdefault(c, []).append(r)
        elif st in ("laser_shadow", "camera_occluded"):
            hidden.setdefault(c, []).append(i)
    # Candidate columns with the row window their line can take: the neighbours' lit rows.
    windows = {}
    for c in {n + d for n in valid_rows for d in (-1, 1)} - set(valid_rows) - {-1, W}:
        near = valid_rows.get(c - 1, []) + valid_rows.get(c + 1, [])
        near += [entries[i][1] for i in hidden.get(c, []) if math.isfinite(entries[i][1])]
        windows[c] = (math.floor(min(near)) - 2.0, math.ceil(max(near)) + 2.0)
    if not windows:
        return entries
    offsets = (np.arange(FOOTPRINT_SAMPLES) + 0.5) / FOOTPRINT_SAMPLES - 0.5
    sub_cols, row_grid, owner = [], [], []
    for c, (lo, hi) in sorted(windows.items()):
        rows = np.arange(lo, hi + 1e-9, 1.0)
        for u in offsets:
            sub_cols.append(np.full(rows.size, c + u))
            row_grid.append(rows)
            owner.append(np.full(rows.size, c))
    sub_cols, row_grid, owner = map(np.concatenate, (sub_cols, row_grid, owner))
    origin = camera.to_world[:3, 3]
    _, d = camera.chief_rays(sub_cols, row_grid)
    hit, p, _ = _intersect(scene, origin, d)
    s = np.where(hit, plane.signed_distance(p), np.nan)
    # Brackets within one sub-column (consecutive samples of the same sub-column and owner).
    same = (sub_cols[:-1] == sub_cols[1:]) & (owner[:-1] == owner[1:])
    bracket = same & ((np.sign(s[:-1]) * np.sign(s[1:]) < 0) | (s[:-1] == 0))
    i = np.nonzero(bracket)[0]
    if not i.size:
        return entries
    row, point, dist = _refine(
        scene, camera, plane, sub_cols[i], row_grid[i], row_grid[i + 1], s[i], s[i + 1]
    )
    ok = np.abs(dist) < PLANE_TOLERANCE_MM
    lit = np.zeros(i.size, dtype=bool)
    lit[ok] = plane.inside_fan(point[ok]) & ~_occluded(
        scene, point[ok], np.broadcast_to(plane.origin, point[ok].shape)
    )
    drop = set()
    added = []
    for c in np.unique(owner[i][lit]):
        sel = np.nonzero(lit & (owner[i] == c))[0]
        sel = sel[np.argsort(row[sel])]
        # One crossing per line: lit samples more than a row apart belong to different lines.
        for group in np.split(sel, np.nonzero(np.diff(row[sel]) > 1.0)[0] + 1):
            r, h = float(row[group].mean()), float(point[group, 2].mean())
            added.append((int(c), r, h, "valid"))
            drop |= {k for k in hidden.get(int(c), []) if abs(entries[k][1] - r) <= 1.0}
    return [e for k, e in enumerate(entries) if k not in drop] + added


def _camera_occluded(scene, camera, plane: LaserPlane, W: int, H: int, seen_valid: set) -> list:
    """Lit points hidden from the camera, in columns without a valid crossing."""
    dirs = plane.fan_directions(FAN_RAYS_PER_COLUMN * W)
    valid, p, _ = _intersect(scene, plane.origin, dirs)
    p = p[valid]
    if not len(p):
        return []
    cols, rows = camera.project(p)
    inside = np.isfinite(cols) & (cols > -0.5) & (cols < W - 0.5) & (rows > -0.5) & (rows < H - 0.5)
    p, cols, rows = p[inside], cols[inside], rows[inside]
    hidden = _occluded(scene, p, np.broadcast_to(camera.to_world[:3, 3], p.shape))
    out = {}
    for c, r, pt in zip(np.rint(cols[hidden]).astype(int), rows[hidden], p[hidden], strict=True):
        if c not in seen_valid and c not in out:
            out[c] = (int(c), float(r), float(pt[2]), "camera_occluded")
    return list(out.values())


def mark_saturated(
    truth: TruthTable, expected_counts: np.ndarray, full_scale: float, radius_px: int = 3
) -> TruthTable:
    """Flag valid crossings whose noise-free frame reaches full scale within ``radius_px`` rows.

    A noise-free value within half a count of full scale is read out as full scale by the ADC.
    """
    sat = np.zeros(len(truth.cols), dtype=bool)
    H = expected_counts.shape[0]
    for i, (c, r, st) in enumerate(zip(truth.cols, truth.rows, truth.state, strict=True)):
        if st != "valid" or not np.isfinite(r):
            continue
        lo, hi = max(int(round(r)) - radius_px, 0), min(int(round(r)) + radius_px + 1, H)
        sat[i] = hi > lo and expected_counts[lo:hi, c].max() >= full_scale - 0.5
    return TruthTable(truth.cols, truth.rows, truth.height_mm, truth.state, sat)
