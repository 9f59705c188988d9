"""Ground truth by ray casting: where the laser line truly crosses each image column.

The true line is the chief-ray image of the curve where the laser sheet's centre plane meets the
surfaces. Per column the camera's chief rays are cast down every row; the line crosses the column
where the first surface hit changes side of the laser plane. Each such bracket is refined on the
row: a hit is the chief ray's float64 intersection with the plane of the hit triangle
(:mod:`bench.render.hits`), and the next step goes straight to the row where that triangle's plane
crosses the laser plane (closed form; an Illinois false-position step when that row leaves the
bracket). A crossing on one triangle is found in two casts and exact to float64 rounding.
Brackets across a depth discontinuity (an occlusion edge) do not converge to the plane and are
dropped (a strip narrower than a row inside one is looked for at sub-rows).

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

import dataclasses
import functools
import math

import numpy as np

from bench.model.truthtable import TruthTable
from bench.render.fan_hits import cast_fan
from bench.render.hits import SceneHits

#: A refined crossing must lie this close to the laser plane (mm) or it is an occlusion edge.
PLANE_TOLERANCE_MM = 1e-4
#: Refinement steps per bracket. A step meets the chief ray with the scene; the next step goes
#: straight to where the hit triangle's plane crosses the laser plane (exact when the crossing
#: lies on that triangle, so most brackets are done in two), else takes a false-position step.
REFINE_ITERATIONS = 4
#: A step this close to the laser plane (mm) has found the crossing: its bracket stops.
CONVERGED_MM = 1e-9
#: Fan rays per image column used to find camera-occluded lit points (the fan is wider than the
#: image, so only part of them land in it; 4 left some columns without any). The fan holds one
#: ray less than this times the width, so that its every other ray is the step edges' fan
#: (``bench.render.fan_hits``).
FAN_RAYS_PER_COLUMN = 16
#: Positions across a pixel's width at which a shadow or occlusion edge column is judged (the
#: smallest lit share it resolves is ~1/16 of the pixel, ~6 % of a line's light).
FOOTPRINT_SAMPLES = 8
#: The states of a crossing the laser or the camera cannot reach.
_HIDDEN = ("laser_shadow", "camera_occluded")


def _coarse_signed_distance(hits, camera, plane, rows: np.ndarray, n_frames: int) -> np.ndarray:
    """Signed distance (mm, float32 precision) to the laser plane of the first hit of every chief
    ray (frames x rows x columns), NaN where the ray escapes. Traced and reduced in Dr.Jit from the
    preliminary intersection (the distance along the ray is all it needs), so only one float per
    ray comes back to numpy."""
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
    t = hits.distance_in_every_frame(ray, n_frames)
    if n_frames > 1:  # the rays of every frame: frame-major copies of this one frame's
        lane = dr.arange(mi.UInt32, dr.width(t)) % (len(rows) * W)
        ray = mi.Ray3f(ray.o, dr.gather(mi.Vector3f, ray.d, lane))
    n = mi.Vector3f(*map(float, plane.normal))
    dist = dr.dot(ray(t) - mi.Point3f(*map(float, plane.origin)), n)
    valid = dr.isfinite(t)
    dr.eval(valid, dist)
    return np.where(valid.numpy(), dist.numpy(), np.nan).reshape(n_frames, len(rows), W)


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
        """(count, 3) unit directions spread evenly over the fan (read-only: shared by every
        frame of a scan, whose laser does not move)."""
        return _fan_directions(tuple(self.axis), tuple(self.fan_axis), self.half_fan, count)


@functools.lru_cache(maxsize=8)
def _fan_directions(axis: tuple, fan_axis: tuple, half_fan: float, count: int) -> np.ndarray:
    angles = np.linspace(-half_fan, half_fan, count)
    directions = np.cos(angles)[:, None] * np.asarray(axis) + np.sin(angles)[:, None] * np.asarray(fan_axis)
    directions.setflags(write=False)
    return directions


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
    if row_range is None:
        row_range = _row_band(scene, camera, LaserPlane(laser_geometry))
    return compute_truths(
        SceneHits(scene), camera, laser_geometry, 1, row_range, row_step=row_step, step_edges=step_edges
    )[0]


def compute_truths(
    hits,
    camera,
    laser_geometry: dict,
    n_frames: int,
    row_range: tuple[float, float],
    *,
    row_step: float = 1.0,
    step_edges: bool = True,
) -> list[TruthTable]:
    """Ray-cast ground truth of ``n_frames`` frames at once, one :class:`TruthTable` each.

    ``hits`` answers first-hit and occlusion queries per frame: a
    :class:`~bench.render.hits.MovingHits` over a scan's frames, or a
    :class:`~bench.render.hits.SceneHits` for one frame. ``row_range``: (first, last) rows that
    hold every crossing of every frame. Each step below casts the rays of every frame in one
    wavefront; a crossing is identified by its key ``frame * W + column`` until the tables are
    split at the end. Other parameters as :func:`compute_truth`.
    """
    plane = LaserPlane(laser_geometry)
    W = camera.width
    lo, hi = row_range
    rows = np.arange(lo, hi + 1e-9, row_step)
    if len(rows) < 2:  # the sheet crosses no row of the view (a tiny film): no target anywhere
        empty = TruthTable(
            cols=np.arange(W, dtype=np.int64),
            rows=np.full(W, np.nan),
            height_mm=np.full(W, np.nan),
            state=np.full(W, "no_target", dtype=object),
            saturated=np.zeros(W, dtype=bool),
        )
        return [empty] * n_frames
    s = _coarse_signed_distance(hits, camera, plane, rows, n_frames)  # (F, R, W)
    # Brackets: consecutive coarse samples of one column on opposite sides of the plane.
    sign_change = (np.sign(s[:, :-1]) * np.sign(s[:, 1:]) < 0) | (s[:, :-1] == 0)
    bf, bi, bc = np.nonzero(sign_change)
    r0, r1 = rows[bi], rows[bi + 1]
    s0, s1 = s[bf, bi, bc], s[bf, bi + 1, bc]
    found_row, found_p, found_s = _refine(hits, camera, plane, bc.astype(np.float64), bf, r0, r1, s0, s1)
    keep = np.abs(found_s) < PLANE_TOLERANCE_MM
    keys_k, rows_k, p_k = bf[keep] * W + bc[keep], found_row[keep], found_p[keep]
    # A bracket across an occluding edge can still hold a crossing on a strip of surface narrower
    # than one row (the belt just visible past a block's top edge): look again at sub-rows.
    more = _sub_row_crossings(hits, camera, plane, bc[~keep], bf[~keep], r0[~keep], r1[~keep])
    if more[0].size:
        keys_k = np.concatenate([keys_k, more[1] * W + more[0]])
        rows_k = np.concatenate([rows_k, more[2]])
        p_k = np.concatenate([p_k, more[3]])
    keys_k = keys_k.astype(np.int64)
    lit = plane.inside_fan(p_k) & ~hits.occluded(p_k, plane.origin, keys_k // W)
    found = _Crossings(keys_k, rows_k, p_k[:, 2].copy(), np.where(lit, "valid", "laser_shadow"))
    # One fan cast serves the occlusion search and (every other ray) the step edges.
    fan = cast_fan(hits, camera, plane, FAN_RAYS_PER_COLUMN * W - 1, n_frames)
    found = found.joined(_camera_occluded(fan, hits, camera, np.unique(keys_k[lit])))
    found = _edge_columns(hits, camera, plane, found, W, n_frames)
    if step_edges:
        from bench.render.step_edges import edge_columns

        edge = edge_columns(hits, camera, plane, laser_geometry, n_frames, fan=fan.every(2))
        found = _mark_step_edges(found, edge)
    present = np.zeros(n_frames * W, dtype=bool)
    present[found.col] = True
    missing = np.flatnonzero(~present)
    found = found.joined(
        _Crossings(
            missing,
            np.full(missing.size, np.nan),
            np.full(missing.size, np.nan),
            np.full(missing.size, "no_target"),
        )
    )
    # By frame and column, then row (a crossing without a row first); stable, so ties keep
    # their order.
    order = np.lexsort((np.where(np.isnan(found.row), -1.0, found.row), found.col))
    keys, state = found.col[order], found.state[order].astype(object)
    bounds = np.searchsorted(keys, np.arange(n_frames + 1) * W)
    return [
        TruthTable(
            cols=keys[a:b] - k * W,
            rows=found.row[order][a:b],
            height_mm=found.height[order][a:b],
            state=state[a:b],
            saturated=np.zeros(b - a, dtype=bool),
        )
        for k, (a, b) in enumerate(zip(bounds[:-1], bounds[1:], strict=True))
    ]


@dataclasses.dataclass(frozen=True)
class _Crossings:
    """Crossings of a batch of frames while they are found: (K,) key (int64: ``frame * W +
    column``), row (px), height (mm) and state (str) arrays."""

    col: np.ndarray
    row: np.ndarray
    height: np.ndarray
    state: np.ndarray

    def joined(self, other: _Crossings) -> _Crossings:
        return _Crossings(
            *(np.concatenate([a, b]) for a, b in zip(self.fields(), other.fields(), strict=True))
        )

    def fields(self) -> tuple:
        return self.col, self.row, self.height, self.state

    def where(self, keep: np.ndarray) -> _Crossings:
        return _Crossings(*(a[keep] for a in self.fields()))


def _mark_step_edges(found: _Crossings, edge: np.ndarray) -> _Crossings:
    """Crossings of step-edge columns become ``edge``: a valid one keeps its row and height, a hidden
    one (shadowed or occluded) keeps its row and loses its height (the centre plane sees no surface
    there). Columns with no crossing at all stay as they are."""
    at_edge = edge[found.col]
    hidden = at_edge & np.isin(found.state, _HIDDEN)
    to_edge = hidden | (at_edge & (found.state == "valid"))
    state = np.where(to_edge, "edge", found.state)
    return _Crossings(found.col, found.row, np.where(hidden, np.nan, found.height), state)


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


def _sub_row_crossings(hits, camera, plane: LaserPlane, cols, frames, r0, r1):
    """Crossings inside coarse brackets that straddle a depth discontinuity.

    Each bracket [r0, r1] of column ``cols`` in frame ``frames`` is sampled at :data:`SUB_ROWS`
    sub-rows; sign changes between consecutive sub-samples are refined like coarse brackets and
    kept where they converge to the plane. Returns (cols (K,) int64, frames (K,) int64, rows (K,),
    points (K, 3)).
    """
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 3)))
    if not len(cols):
        return empty
    t = np.linspace(0.0, 1.0, SUB_ROWS + 1)
    rows = r0[:, None] + (r1 - r0)[:, None] * t[None, :]  # (B, S+1)
    sub_cols = np.repeat(cols.astype(np.float64), SUB_ROWS + 1)
    origin = camera.to_world[:3, 3]
    _, d = camera.chief_rays(sub_cols, rows.ravel())
    hit, p, _ = hits.first(origin, d, np.repeat(frames, SUB_ROWS + 1))
    s = np.where(hit, plane.signed_distance(p), np.nan).reshape(rows.shape)
    change = (np.sign(s[:, :-1]) * np.sign(s[:, 1:]) < 0) | (s[:, :-1] == 0)
    bi, si = np.nonzero(change)
    if not bi.size:
        return empty
    # A sub-bracket is 1/16 row wide: three steps already converge.
    row, point, dist = _refine(
        hits,
        camera,
        plane,
        cols[bi].astype(np.float64),
        frames[bi],
        rows[bi, si],
        rows[bi, si + 1],
        s[bi, si],
        s[bi, si + 1],
        iterations=3,
    )
    ok = np.abs(dist) < PLANE_TOLERANCE_MM
    return cols[bi][ok].astype(np.int64), frames[bi][ok].astype(np.int64), row[ok], point[ok]


def _refine(
    hits, camera, plane: LaserPlane, cols, frames, r0, r1, s0, s1, iterations: int = REFINE_ITERATIONS
):
    """Refine every bracket [r0, r1] of column ``cols`` in frame ``frames`` to its crossing;
    returns (row, point, distance).

    Each step casts the chief ray at the current guess (``hits``: :class:`~bench.render.hits.SceneHits`)
    and keeps the half-bracket whose ends are on opposite sides of the laser plane. The next guess
    is the row where the hit triangle's own plane crosses the laser plane
    (``CameraModel.chief_row_on_planes``) when that row lies inside the bracket, else an Illinois
    false-position step. A bracket stops once a step lies within :data:`CONVERGED_MM` of the
    plane. One across an occlusion edge never gets there: it stops when two hit triangles in a
    row have their crossings outside the bracket and it is still farther than
    :data:`PLANE_TOLERANCE_MM`, and keeps its last step, which the caller drops.
    """
    origin = camera.to_world[:3, 3]
    n_brackets = len(cols)
    r0, r1, s0, s1 = (np.array(a, dtype=np.float64) for a in (r0, r1, s0, s1))
    row = (r0 + r1) / 2
    point = np.zeros((n_brackets, 3))
    dist = np.full(n_brackets, np.inf)
    last_side = np.zeros(n_brackets)
    guess = _false_position(r0, r1, s0, s1)
    misses = np.zeros(n_brackets, dtype=np.int64)  # steps in a row whose triangle's crossing fell outside
    active = np.arange(n_brackets)
    for _ in range(iterations):
        if not active.size:
            break
        a0, a1, b0, b1, g = r0[active], r1[active], s0[active], s1[active], guess[active]
        _, d = camera.chief_rays(cols[active], g)
        valid, exact, normal = hits.first(origin, d, frames[active])
        found = np.where(valid, plane.signed_distance(exact), np.nan)
        left = np.sign(found) == np.sign(b0)
        side = last_side[active]
        # Illinois: halve the retained end's value when the same side is kept twice in a row.
        s1[active] = b1 = np.where(left, np.where(side == 1, b1 / 2, b1), found)
        r1[active] = a1 = np.where(left, a1, g)
        s0[active] = b0 = np.where(left, found, np.where(side == -1, b0 / 2, b0))
        r0[active] = a0 = np.where(left, g, a0)
        last_side[active] = np.where(left, 1, -1)
        row[active], point[active], dist[active] = g, exact, found
        on_facet = camera.chief_row_on_planes(cols[active], exact, normal, plane.origin, plane.normal)
        inside = valid & (on_facet > np.minimum(a0, a1)) & (on_facet < np.maximum(a0, a1))
        guess[active] = np.where(inside, on_facet, _false_position(a0, a1, b0, b1))
        misses[active] = np.where(inside, 0, misses[active] + 1)
        # Done: on the plane, or far from it with two hit triangles in a row whose crossings lie
        # outside the bracket (an occlusion edge; a true crossing the caller's sub-row search
        # then finds on its own strip).
        done = (np.abs(found) < CONVERGED_MM) | (
            (misses[active] >= 2) & ~(np.abs(found) < PLANE_TOLERANCE_MM)
        )
        active = active[~done]
    return row, point, dist


def _false_position(r0, r1, s0, s1) -> np.ndarray:
    """The false-position row of brackets (r0, r1) with plane distances (s0, s1), inside them."""
    with np.errstate(divide="ignore", invalid="ignore"):
        guess = np.where(s1 != s0, r1 - s1 * (r1 - r0) / (s1 - s0), (r0 + r1) / 2)
    guess = np.where(np.isfinite(guess), guess, (r0 + r1) / 2)
    return np.clip(guess, np.minimum(r0, r1), np.maximum(r0, r1))


def _edge_columns(hits, camera, plane: LaserPlane, found: _Crossings, W: int, n_frames: int) -> _Crossings:
    """Columns a shadow or occlusion edge runs through, judged over the pixel's width.

    A column whose centre sees no lit line but which borders a column of the same frame that does
    is sampled at :data:`FOOTPRINT_SAMPLES` positions across its width. Where any of them sees the
    lit line the pixel does record laser light (a real sensor sees it, and extractors report it),
    so the column gets a ``valid`` crossing at the mean row and height of the lit samples,
    replacing the centre's hidden crossing of the same line (within one row).
    """
    valid = found.state == "valid"
    hidden = np.isin(found.state, _HIDDEN)
    # Columns without a valid crossing beside one with it, in the frame's own row of columns
    # (a (frames, W) mask: sorted keys, as set operations on the keys give them, in one pass).
    lit = np.zeros(n_frames * W, dtype=bool)
    lit[found.col[valid]] = True
    lit = lit.reshape(n_frames, W)
    beside = np.zeros_like(lit)
    beside[:, 1:] |= lit[:, :-1]
    beside[:, :-1] |= lit[:, 1:]
    candidates = np.flatnonzero(beside & ~lit)
    if not candidates.size:
        return found

    def padded(keys):
        """Index into per-frame rows of W + 2 slots: column c of frame k at k * (W + 2) + c + 1."""
        return (keys // W) * (W + 2) + keys % W + 1

    # The row window a candidate's line can take: its neighbours' lit rows and its own hidden ones.
    size = n_frames * (W + 2)
    low, high = np.full(size, np.inf), np.full(size, -np.inf)
    np.minimum.at(low, padded(found.col[valid]), found.row[valid])
    np.maximum.at(high, padded(found.col[valid]), found.row[valid])
    own = hidden & np.isfinite(found.row)
    own_low, own_high = np.full(size, np.inf), np.full(size, -np.inf)
    np.minimum.at(own_low, padded(found.col[own]), found.row[own])
    np.maximum.at(own_high, padded(found.col[own]), found.row[own])
    at = padded(candidates)
    lo = np.floor(np.minimum.reduce([low[at - 1], low[at + 1], own_low[at]])) - 2.0
    hi = np.ceil(np.maximum.reduce([high[at - 1], high[at + 1], own_high[at]])) + 2.0
    # Every candidate's rows lo..hi at each sub-column offset, candidate by candidate.
    offsets = (np.arange(FOOTPRINT_SAMPLES) + 0.5) / FOOTPRINT_SAMPLES - 0.5
    n_rows = np.floor(hi - lo + 1e-9).astype(np.int64) + 1
    per_candidate = n_rows * FOOTPRINT_SAMPLES
    owner = np.repeat(candidates, per_candidate)  # keys
    start = np.repeat(np.cumsum(per_candidate) - per_candidate, per_candidate)
    within = np.arange(owner.size) - start  # index inside the candidate's block
    n_own = np.repeat(n_rows, per_candidate)
    sub_cols = owner % W + offsets[within // n_own]
    row_grid = np.repeat(lo, per_candidate) + (within % n_own)
    origin = camera.to_world[:3, 3]
    _, d = camera.chief_rays(sub_cols, row_grid)
    hit, p, _ = hits.first(origin, d, owner // W)
    s = np.where(hit, plane.signed_distance(p), np.nan)
    # Brackets within one sub-column (consecutive samples of the same sub-column and owner).
    same = (sub_cols[:-1] == sub_cols[1:]) & (owner[:-1] == owner[1:])
    bracket = same & ((np.sign(s[:-1]) * np.sign(s[1:]) < 0) | (s[:-1] == 0))
    i = np.nonzero(bracket)[0]
    if not i.size:
        return found
    frames = owner[i] // W
    row, point, dist = _refine(
        hits, camera, plane, sub_cols[i], frames, row_grid[i], row_grid[i + 1], s[i], s[i + 1]
    )
    ok = np.abs(dist) < PLANE_TOLERANCE_MM
    lit = np.zeros(i.size, dtype=bool)
    lit[ok] = plane.inside_fan(point[ok]) & ~hits.occluded(point[ok], plane.origin, frames[ok])
    # One crossing per line: a candidate's lit samples, by row, split where more than a row apart.
    sel = np.nonzero(lit)[0]
    sel = sel[np.lexsort((row[sel], owner[i][sel]))]
    key, sel_row = owner[i][sel], row[sel]
    starts = np.ones(sel.size, dtype=bool)
    starts[1:] = (key[1:] != key[:-1]) | (np.diff(sel_row) > 1.0)
    group = np.cumsum(starts) - 1
    count = np.bincount(group)
    added_key = key[starts]
    added_row = np.bincount(group, weights=sel_row) / count
    added_height = np.bincount(group, weights=point[sel, 2]) / count
    # The hidden crossings of the same line (same key, within one row) give way.
    drop = np.zeros(found.col.size, dtype=bool)
    by_key = np.argsort(found.col, kind="stable")
    first, last = np.searchsorted(found.col[by_key], [added_key, added_key + 1])
    for a, b, r in zip(first, last, added_row, strict=True):
        idx = by_key[a:b]
        drop[idx] |= hidden[idx] & (np.abs(found.row[idx] - r) <= 1.0)
    added = _Crossings(
        added_key.astype(np.int64),
        added_row.astype(np.float64),
        added_height.astype(np.float64),
        np.full(added_key.size, "valid"),
    )
    return found.where(~drop).joined(added)


def _camera_occluded(fan, hits, camera, seen_valid: np.ndarray) -> _Crossings:
    """Lit points hidden from the camera, one per column without a valid crossing (``seen_valid``:
    the keys of those with one): the first of the fan's rays (``fan``: a
    :class:`~bench.render.fan_hits.FanHits` in every frame) that lands there, in every frame."""
    W = camera.width
    none = _Crossings(np.zeros(0, np.int64), np.zeros(0), np.zeros(0), np.zeros(0, dtype="<U15"))
    p, cols, rows, frames = fan.points, fan.cols, fan.rows, fan.frames
    if not len(p):
        return none
    hidden = hits.occluded(p, camera.to_world[:3, 3], frames)
    key = frames[hidden] * W + np.rint(cols[hidden]).astype(np.int64)
    new = ~np.isin(key, seen_valid)
    key, rows, heights = key[new], rows[hidden][new], p[hidden][new, 2]
    _, first = np.unique(key, return_index=True)
    first = np.sort(first)  # in the fan's order
    return _Crossings(key[first], rows[first], heights[first], np.full(first.size, "camera_occluded"))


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
