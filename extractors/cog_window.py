"""``cog_window``: the textbook chapter's centre of gravity (fixed window on the first maximum)."""

from __future__ import annotations

from extractors.cog import CentreOfGravity


class WindowCentreOfGravity(CentreOfGravity):
    """Centre of gravity over a fixed window centred on the column's *first* maximum sample.

    The same background-subtracted first moment as :class:`extractors.cog.CentreOfGravity`::

        r = p + sum_k k w_k / sum_k w_k,    w_k = max(I(p + k) - b, 0),  k = -h .. h

    but ``p`` is the first (topmost) sample equal to the column maximum, as the textbook chapter
    places its window, with no plateau handling. On an unclipped line this is ``cog``. On a clipped
    plateau the maximum is a run of tied samples; the window sits on its upper end, cuts off the
    lower flank and the centroid is pulled upwards (towards smaller rows): a one-directional bias,
    i.e. a height *overestimate* at a glossy apex. ``cog`` centres the window on the plateau's
    middle instead and stays unbiased there; the pair shows why the centring matters.

    Parameters
    ----------
    threshold, half_width, policy, min_separation
        See :data:`extractors.columns.COMMON_PARAMETERS` (``half_width``: the fixed window, px).

    Returns
    -------
    LineResult
        ``rows`` : (W,) float64 px; ``width`` : second-moment sigma (px); ``peak`` : raw maximum
        (counts).

    References
    ----------
    Fisher, R. B. and Naidu, D. K. (1996), "A comparison of algorithms for subpixel peak
    detection", in *Image Technology*, Springer, pp. 385-404 -- the centre-of-mass estimator
    over a window around the maximum pixel.
    """

    name = "cog_window"
    description = "textbook CoG: fixed window on the first maximum sample, no plateau handling"
    reference = "Fisher & Naidu 1996, A comparison of algorithms for subpixel peak detection"
    centre_on_plateau = False
