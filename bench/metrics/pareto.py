"""The time/error Pareto front: the points no other point beats in both coordinates.

One definition for every table and plot that marks a front (``laserbench perf``'s fronts, the
report's Pareto plots, the summary's ranking).
"""

from __future__ import annotations

import numpy as np

__all__ = ["pareto_front"]


def pareto_front(x, y) -> list[int]:
    """Indices of the non-dominated points, lower being better in both coordinates.

    A point is dominated when another is at least as good in both coordinates and better in one;
    two identical points do not dominate each other (both are on the front). Points with a
    non-finite coordinate are never on the front and dominate nothing.

    Parameters
    ----------
    x, y : (N,) float
        E.g. ms per frame and rms error, px.

    Returns
    -------
    list of int
        Front indices in increasing ``x`` (then ``y``, then index): the order a step plot draws.
    """
    x = np.asarray(x, dtype=np.float64).ravel()
    y = np.asarray(y, dtype=np.float64).ravel()
    if x.shape != y.shape:
        raise ValueError(f"pareto_front: x has {x.size} points, y {y.size}")
    ok = np.flatnonzero(np.isfinite(x) & np.isfinite(y))
    px, py = x[ok], y[ok]
    # (i, j): point j dominates point i. N is a handful of extractors, so N x N is nothing.
    no_worse = (px[None, :] <= px[:, None]) & (py[None, :] <= py[:, None])
    better = (px[None, :] < px[:, None]) | (py[None, :] < py[:, None])
    front = ok[~np.any(no_worse & better, axis=1)]
    order = np.lexsort((front, y[front], x[front]))
    return [int(i) for i in front[order]]
