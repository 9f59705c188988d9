"""Placing labels beside plotted points so that none overlaps another label, a marker or the legend.

A greedy search in display coordinates: each label tries offsets on growing rings around its
point, in a fixed order of angles, and takes the first whose box is free; a label moved far from
its point gets a thin leader line. Used by the Pareto figures.
"""

from __future__ import annotations

import math

import numpy as np

#: Label offsets tried by :func:`place_labels`, points from the marker: rings of growing radius.
_LABEL_RADII_PT = (5.0, 11.0, 18.0, 27.0, 38.0, 52.0, 70.0, 92.0, 120.0)
_LABEL_ANGLES = (
    30,
    -30,
    150,
    -150,
    90,
    -90,
    0,
    180,
    60,
    -60,
    120,
    -120,
    15,
    -15,
    165,
    -165,
    45,
    -45,
    135,
    -135,
    75,
    -75,
    105,
    -105,
)
#: Half the side of the box a marker occupies, points (a scatter marker of s=30 is ~5.5 pt wide).
_MARKER_HALF_PT = 3.5


def place_labels(ax, xy, texts, *, fontsize: float = 7.0):
    """Annotate points so that no two labels, and no label and marker, overlap.

    A greedy placement in display coordinates: the figure's layout is settled first (one draw)
    and then frozen, so the geometry measured here is the one saved; each label (left to right)
    takes the first offset of a ring around its point (:data:`_LABEL_RADII_PT`, nearest first)
    whose text box meets no box already taken (markers and earlier labels) and stays inside the
    axes; labels moved beyond the first ring get a thin leader line. Where no offset is free the
    one with the least overlap is kept.

    Parameters
    ----------
    ax : matplotlib Axes
    xy : sequence of (x, y), data coordinates of the points
    texts : sequence of str, one label per point

    Returns
    -------
    list of matplotlib Annotation, in the order of ``texts``
    """
    from matplotlib.transforms import Bbox

    fig = ax.figure
    fig.canvas.draw()  # runs the layout engine: axes positions are final after this
    fig.set_layout_engine("none")
    renderer = fig.canvas.get_renderer()
    to_px = fig.dpi / 72.0
    area = ax.get_window_extent(renderer)
    pts = [ax.transData.transform((float(x), float(y))) for x, y in xy]
    half = _MARKER_HALF_PT * to_px
    # Every marker on the axes (other series too) is a box a label must not cover.
    markers = list(pts)
    for coll in ax.collections:
        offsets = np.asarray(coll.get_offsets(), dtype=np.float64).reshape(-1, 2)
        markers += [ax.transData.transform(o) for o in offsets if np.isfinite(o).all()]
    taken = [Bbox.from_extents(px - half, py - half, px + half, py + half) for px, py in markers]
    legend = ax.get_legend()
    if legend is not None:  # a legend at "best" is placed from the markers and lines, not the labels
        taken.append(legend.get_window_extent(renderer))

    def overlap(box) -> float:
        total = sum(_intersection(box, other) for other in taken)
        inside = _intersection(box, area)
        return total + (box.width * box.height - inside) * 4.0  # leaving the axes costs more

    order = sorted(range(len(texts)), key=lambda i: (pts[i][0], pts[i][1]))
    out: list = [None] * len(texts)
    for i in order:
        # The text's size, measured once; each candidate's box is then arithmetic.
        probe = ax.annotate(texts[i], xy[i], xytext=(0, 0), textcoords="offset points", fontsize=fontsize)
        size = probe.get_window_extent(renderer)
        w, h = size.width + 2.0, size.height + 2.0
        probe.remove()
        px, py = pts[i]
        best = None
        for r in _LABEL_RADII_PT:
            for a in _LABEL_ANGLES:
                dx, dy = r * math.cos(math.radians(a)), r * math.sin(math.radians(a))
                x0 = px + dx * to_px - (0.0 if dx > 1e-9 else w if dx < -1e-9 else w / 2)
                y0 = py + dy * to_px - (0.0 if dy > 1e-9 else h if dy < -1e-9 else h / 2)
                box = Bbox.from_bounds(x0, y0, w, h)
                cost = overlap(box)
                if best is None or cost < best[0]:
                    best = (cost, r, dx, dy, box)
                if cost <= 0:
                    break
            if best[0] <= 0:
                break
        _, r, dx, dy, box = best
        out[i] = ax.annotate(
            texts[i],
            xy[i],
            xytext=(dx, dy),
            textcoords="offset points",
            ha="left" if dx > 1e-9 else "right" if dx < -1e-9 else "center",
            va="bottom" if dy > 1e-9 else "top" if dy < -1e-9 else "center",
            fontsize=fontsize,
            arrowprops=(
                dict(arrowstyle="-", lw=0.5, color="0.45", shrinkA=0, shrinkB=2)
                if r > _LABEL_RADII_PT[0]
                else None
            ),
        )
        taken.append(box)
    return out


def _intersection(a, b) -> float:
    """Area shared by two display-coordinate boxes, px²."""
    w = min(a.x1, b.x1) - max(a.x0, b.x0)
    h = min(a.y1, b.y1) - max(a.y0, b.y0)
    return w * h if w > 0 and h > 0 else 0.0
