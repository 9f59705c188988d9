"""The report's figures: one function per plot type, each returning a matplotlib ``Figure``.

Figures are built on :class:`matplotlib.figure.Figure` with the Agg canvas attached directly,
never through ``pyplot``: no global figure state, no GUI backend, safe in a headless process.
:func:`to_png` renders one to PNG bytes at a modest resolution (the report embeds and commits
them). Missing data stays missing: NaN samples break a line, they are never bridged.

Plot types
----------
:func:`camera_view`    a frame as the camera sees it, segment columns marked
:func:`cross_section`  counts along one image column, true row(s) and full scale marked
:func:`line_plot`      series against x, optional shaded x-spans, reference line, second axis
:func:`grouped_bars`   one bar group per category, one bar per series
:func:`image_map`      a 2-D map (range image, error map) with invalid pixels in a flat colour
:func:`pareto`         time against error, the non-dominated front and an optional floor line
:func:`sigma_calibration`  predicted sigma against measured error (binned), one line per extractor

Pareto labels are placed by :mod:`bench.reporting.label_placement` (no label over another or a
marker).
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from bench.metrics.pareto import pareto_front
from bench.reporting.label_placement import place_labels

__all__ = [
    "DPI",
    "SPAN_COLOURS",
    "camera_view",
    "cross_section",
    "grouped_bars",
    "image_map",
    "line_plot",
    "pareto",
    "segment_spans",
    "sigma_calibration",
    "to_png",
]

#: Resolution of the PNGs (the report commits them: keep them small).
DPI = 100
#: Colours of shaded column segments (and of their marks in the camera view).
SPAN_COLOURS = {"saturated": "#ff7f0e", "shadowed": "#7f7f7f"}
_WIDE = (11.0, 4.0)


def _figure(size: tuple[float, float] = _WIDE) -> Figure:
    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _legend(ax, **kwargs) -> None:
    """A legend when something is labelled (an all-NaN result plots nothing: no empty legend)."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**kwargs)


def to_png(fig: Figure, dpi: int = DPI) -> bytes:
    """Render a figure to an 8-bit palette PNG (no metadata, so equal figures give equal bytes).

    The palette (256 colours, no dithering) keeps noisy camera views and dense line plots small
    enough to commit and embed; plots use far fewer distinct colours than that.
    """
    from PIL import Image

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    buf.seek(0)
    with Image.open(buf) as image:
        rgb = image.convert("RGB")
    small = rgb.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    out = io.BytesIO()
    small.save(out, format="PNG", optimize=True)
    return out.getvalue()


def segment_spans(segments: np.ndarray, name: str) -> list[tuple[float, float]]:
    """Column runs of one segment as x spans covering whole pixels.

    Parameters
    ----------
    segments : (W,) str
        Per-column segment name (``TruthTable.column_segments``).
    name : str
        Segment to find.

    Returns
    -------
    list of (x0, x1)
        ``(first - 0.5, last + 0.5)`` per run of consecutive columns, in columns.
    """
    mask = np.asarray(segments) == name
    edges = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    starts, stops = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
    return [(float(a) - 0.5, float(b) - 0.5) for a, b in zip(starts, stops, strict=True)]


def _shade(ax, spans: Mapping[str, Sequence[tuple[float, float]]], alpha: float = 0.18) -> list[Patch]:
    """Shade x spans per label on ``ax``; returns legend handles for the labels that occur."""
    handles = []
    for label, runs in spans.items():
        if not runs:
            continue
        colour = SPAN_COLOURS.get(label, "#bcbd22")
        for x0, x1 in runs:
            ax.axvspan(x0, x1, color=colour, alpha=alpha, lw=0)
        handles.append(Patch(color=colour, alpha=max(alpha, 0.4), label=f"{label} columns"))
    return handles


#: Bounds of a camera view's height over width (the frame's aspect ratio is kept inside them).
_MIN_VIEW_RATIO, _MAX_VIEW_RATIO = 0.1, 3.0


def _count_limits(img: np.ndarray, full_scale: float) -> tuple[float, float]:
    """Grey-scale limits of a camera view: 0 to ``full_scale``, or the finite range of the image
    where that is no range (a float frame of negative or non-finite counts: -1e30 everywhere)."""
    if math.isfinite(full_scale) and full_scale > 0:
        return 0.0, float(full_scale)
    finite = np.asarray(img, dtype=np.float64)
    finite = finite[np.isfinite(finite)]
    if not finite.size:
        return 0.0, 1.0
    return float(finite.min()), float(finite.max())  # equal limits draw one flat grey


# ------------------------------------------------------------------------------------- plot types


def camera_view(
    image: np.ndarray,
    spans: Mapping[str, Sequence[tuple[float, float]]],
    *,
    full_scale: float,
    inverted: bool = False,
    title: str = "",
) -> Figure:
    """The frame in counts, with marked column spans (tinted, and a solid bar along the bottom).

    Parameters
    ----------
    image : (H, W) uint8, uint16 or float
        Sensor counts.
    spans : dict of str -> list of (x0, x1)
        Column spans per label (see :func:`segment_spans`).
    full_scale : float
        Counts shown as white (black when inverted).
    inverted : bool
        Dark line on a light background (as printed in the chapter).
    """
    img = np.asarray(image)
    h, w = img.shape
    # The figure follows the frame's aspect ratio within bounds: a 480x1 frame would otherwise
    # ask for a figure thousands of inches tall. Beyond them the pixels are stretched instead.
    ratio = h / w
    shown = min(max(ratio, _MIN_VIEW_RATIO), _MAX_VIEW_RATIO)
    fig = _figure((6.6, 6.6 * shown * 0.92 + 0.6))
    ax = fig.add_subplot()
    vmin, vmax = _count_limits(img, full_scale)
    ax.imshow(
        img,
        cmap="gray_r" if inverted else "gray",
        vmin=vmin,
        vmax=vmax,
        interpolation="nearest",
        aspect="equal" if shown == ratio else "auto",
    )
    handles = _shade(ax, spans, alpha=0.12)
    for label, runs in spans.items():
        for x0, x1 in runs:
            ax.axvspan(x0, x1, ymin=0.0, ymax=0.03, color=SPAN_COLOURS.get(label, "#bcbd22"), lw=0)
    ax.set_xlabel("column (px)")
    ax.set_ylabel("row (px)")
    ax.set_title(title + (" (inverted)" if inverted else ""), fontsize=10)
    if handles:
        ax.legend(handles=handles, loc="upper right", fontsize=8, framealpha=0.8)
    return fig


def cross_section(
    counts: np.ndarray,
    *,
    true_rows: Sequence[float],
    full_scale: float,
    window: tuple[int, int] | None = None,
    title: str = "",
) -> Figure:
    """Counts along one column against the row, with the true row(s) and full scale marked.

    Parameters
    ----------
    counts : (H,) counts
        One image column.
    true_rows : sequence of float
        True subpixel rows of the line in this column (px).
    full_scale : float
        ADC full scale, counts; pixels at it are marked as clipped.
    window : (row_min, row_max) or None
        Half-open range of rows to show; None: the whole column.
    """
    values = np.asarray(counts, dtype=np.float64)
    r0, r1 = window if window is not None else (0, values.size)
    r0, r1 = max(int(r0), 0), min(int(r1), values.size)
    rows = np.arange(r0, r1)
    v = values[r0:r1]
    fig = _figure((5.4, 3.6))
    ax = fig.add_subplot()
    ax.plot(rows, v, drawstyle="steps-mid", color="#1f77b4", lw=1.2, label="counts")
    clipped = v >= full_scale
    if clipped.any():
        ax.plot(
            rows[clipped], v[clipped], "o", ms=4, color="#d62728", label=f"clipped ({int(clipped.sum())} px)"
        )
    ax.axhline(full_scale, ls="--", lw=0.8, color="#d62728", label=f"full scale {full_scale:g}")
    for i, r in enumerate(true_rows):
        ax.axvline(r, color="black", lw=1.0, ls=":", label="true row" if i == 0 else None)
    ax.set_ylim(0, full_scale * 1.08)
    ax.set_xlabel("row (px)")
    ax.set_ylabel("counts")
    ax.set_title(title, fontsize=10)
    _legend(ax, fontsize=8, loc="upper left")
    return fig


def line_plot(
    series: Mapping[str, tuple[np.ndarray, np.ndarray]],
    *,
    xlabel: str,
    ylabel: str,
    title: str = "",
    reference: tuple[str, np.ndarray, np.ndarray] | None = None,
    spans: Mapping[str, Sequence[tuple[float, float]]] | None = None,
    twin: tuple[str, np.ndarray, np.ndarray] | None = None,
    logx: bool = False,
    logy: bool = False,
    ylim: tuple[float, float] | None = None,
    markers: bool = False,
    facet_cols: int = 0,
    size: tuple[float, float] = _WIDE,
) -> Figure:
    """Series against x; NaN samples leave gaps (matplotlib breaks a line at NaN).

    Parameters
    ----------
    series : dict of label -> (x, y), each (N,) float
        One line per label.
    reference : (label, x, y) or None
        Drawn first, thick and grey (e.g. the truth), in every panel.
    spans : dict of str -> list of (x0, x1) or None
        Shaded x ranges per label (e.g. saturated / shadowed columns), in every panel.
    twin : (label, x, y) or None
        A dashed line on a second y axis (e.g. saturated share); single-panel plots only.
    logx, logy : bool
        Logarithmic x / y axis.
    ylim : (low, high) or None
        y range; None: automatic.
    markers : bool
        Mark each sample (for short sweeps).
    facet_cols : int
        0: every series in one panel. ``k > 0``: small multiples, one panel per series, ``k``
        panels a row, shared axes (for many overlapping noisy series).
    """
    if facet_cols > 0 and twin is not None:
        raise ValueError("line_plot: twin needs a single panel (facet_cols=0)")
    n = max(len(series), 1)
    if facet_cols > 0:
        nrows = math.ceil(n / facet_cols)
        fig = _figure((size[0], 1.9 * nrows + 0.8))
        axes = fig.subplots(nrows, facet_cols, sharex=True, sharey=True, squeeze=False).ravel()
        for ax in axes[n:]:
            ax.set_visible(False)
        panels = [(axes[i], {k: v}) for i, (k, v) in enumerate(series.items())]
    else:
        fig = _figure(size)
        ax = fig.add_subplot()
        panels = [(ax, dict(series))]
    colours = [f"C{i % 10}" for i in range(n)]
    handles: list[Patch] = []
    k = 0
    for ax, group in panels:
        handles = _shade(ax, spans or {})
        if reference is not None:
            label, x, y = reference
            ax.plot(x, y, color="0.6", lw=3.5, label=label, zorder=1)
        for label, (x, y) in group.items():
            ax.plot(
                x, y, lw=0.9, color=colours[k], marker="o" if markers else None, ms=3, label=label, zorder=2
            )
            k += 1
        if logx:
            ax.set_xscale("log")
        if logy:
            ax.set_yscale("log")
        _plain_log_labels(ax, x=logx, y=logy)
        if ylim is not None:
            ax.set_ylim(*ylim)
        ax.grid(alpha=0.3)
        if facet_cols > 0:
            ax.set_title(next(iter(group)), fontsize=9, pad=2)
            ax.tick_params(labelsize=8)
    if facet_cols > 0:
        fig.supxlabel(xlabel, fontsize=10)
        fig.supylabel(ylabel, fontsize=10)
        fig.suptitle(title, fontsize=10)
        if handles:
            fig.legend(handles=handles, fontsize=8, loc="outside lower right", ncols=len(handles))
        return fig
    ax = panels[0][0]
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    lines, labels = ax.get_legend_handles_labels()
    if twin is not None:
        label, x, y = twin
        ax2 = ax.twinx()
        (line,) = ax2.plot(x, y, color="black", ls="--", lw=1.0, label=label)
        ax2.set_ylabel(label)
        ax2.set_ylim(0, 1.05)
        lines, labels = lines + [line], labels + [label]
    ax.legend(
        lines + handles,
        labels + [h.get_label() for h in handles],
        fontsize=7,
        ncols=2,
        loc="center left",
        bbox_to_anchor=(1.08 if twin is not None else 1.01, 0.5),
    )
    return fig


def grouped_bars(
    categories: Sequence[str],
    groups: Mapping[str, Sequence[float]],
    *,
    ylabel: str,
    title: str = "",
    log: bool = False,
) -> Figure:
    """One group of bars per category (e.g. extractor), one bar per series (e.g. segment).

    Parameters
    ----------
    categories : sequence of str
        x tick labels, length C.
    groups : dict of label -> (C,) float
        Bar heights; NaN bars are left out.
    log : bool
        Logarithmic y axis.
    """
    fig = _figure((max(7.5, 0.75 * len(categories) + 4.5), 3.6))
    ax = fig.add_subplot()
    n = max(len(groups), 1)
    width = 0.8 / n
    x = np.arange(len(categories), dtype=np.float64)
    for i, (label, values) in enumerate(groups.items()):
        vals = np.asarray(values, dtype=np.float64)
        ok = np.isfinite(vals) & ((vals > 0) if log else True)
        if not ok.any():
            continue  # an empty series (a segment the scene lacks) gets no legend entry
        ax.bar(x[ok] + (i - (n - 1) / 2) * width, vals[ok], width, label=label)
    ax.set_xticks(x, list(categories), rotation=30, ha="right", fontsize=8)
    if log:
        ax.set_yscale("log")
        _plain_log_labels(ax, y=True)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    _legend(ax, fontsize=8, loc="center left", bbox_to_anchor=(1.01, 0.5))
    return fig


def image_map(
    values: np.ndarray,
    *,
    cmap: str,
    label: str,
    title: str = "",
    extent: tuple[float, float, float, float] | None = None,
    xlabel: str = "x (mm)",
    ylabel: str = "y (mm)",
    symmetric: bool = False,
    percentile: float = 99.0,
    invalid_colour: str = "black",
    overlays: Mapping[str, tuple[np.ndarray, str]] | None = None,
) -> Figure:
    """A 2-D map with a colour bar; NaN pixels in ``invalid_colour``, optional flat-colour overlays.

    Parameters
    ----------
    values : (F, W) float
        Map values (mm); NaN where invalid.
    cmap : str
        Matplotlib colour map; ``"gray"`` is lifted off black so invalid pixels stand apart.
    label : str
        Colour bar label.
    extent : (left, right, bottom, top) or None
        Data coordinates of the outer pixel edges (as ``imshow``); None: pixel indices.
    symmetric : bool
        Colour limits ``±percentile(|values|)`` (error maps); else ``percentile`` of the range.
    overlays : dict of label -> ((F, W) bool, colour) or None
        Pixels painted in a flat colour on top (e.g. false holes), listed in the legend.
    """
    v = np.asarray(values, dtype=np.float64)
    finite = v[np.isfinite(v)]
    if symmetric:
        lim = float(np.percentile(np.abs(finite), percentile)) if finite.size else 1.0
        vmin, vmax = -(lim or 1.0), lim or 1.0
    elif finite.size:
        vmin = float(np.percentile(finite, 100 - percentile))
        vmax = float(np.percentile(finite, percentile))
    else:
        vmin, vmax = 0.0, 1.0
    if cmap == "gray":
        colours = ListedColormap(np.linspace(0.22, 1.0, 256)[:, None].repeat(3, axis=1))
    else:
        from matplotlib import colormaps

        colours = colormaps[cmap].copy()
    colours = colours.with_extremes(bad=invalid_colour)
    f, w = v.shape
    ratio = f / w  # map height over width, in data units
    if extent is not None:
        ratio = abs(extent[3] - extent[2]) / max(abs(extent[1] - extent[0]), 1e-12)
    # A map that would end up a sliver is stretched instead: readability over true aspect.
    aspect = "equal" if 0.1 < ratio < 3 else "auto"
    shown = min(max(ratio, 0.25), 1.2)
    fig = _figure((8.5, 6.6 * shown + 1.3))
    ax = fig.add_subplot()
    im = ax.imshow(
        np.ma.masked_invalid(v),
        cmap=colours,
        vmin=vmin,
        vmax=vmax,
        extent=extent,
        origin="upper",
        aspect=aspect,
        interpolation="nearest",
    )
    handles = [Patch(color=invalid_colour, label="invalid")]
    for name, (mask, colour) in (overlays or {}).items():
        m = np.asarray(mask, dtype=bool)
        if not m.any():
            continue
        rgba = np.zeros((*m.shape, 4))
        rgba[m] = (*_rgb(colour), 1.0)
        ax.imshow(rgba, extent=extent, origin="upper", aspect=aspect, interpolation="nearest")
        handles.append(Patch(color=colour, label=f"{name} ({int(m.sum())} px)"))
    # A colour bar the layout engine knows about, so its label stays inside the figure (an inset
    # colour bar sits outside the axes the constrained layout reserves room for).
    fig.colorbar(im, ax=ax, label=label, fraction=0.04, pad=0.02)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.legend(handles=handles, fontsize=7, loc="upper right", framealpha=0.8)
    return fig


def _rgb(colour: str) -> tuple[float, float, float]:
    from matplotlib.colors import to_rgb

    return to_rgb(colour)


def pareto(
    series: Mapping[str, Sequence[tuple[str, float, float]]],
    *,
    floor: tuple[str, float] | None = None,
    xlabel: str = "time per frame (ms)",
    ylabel: str = "rms error (px)",
    title: str = "",
) -> Figure:
    """Time against error per extractor; the first series' non-dominated front is drawn as a step.

    Parameters
    ----------
    series : dict of label -> list of (name, time, error)
        Points per series (e.g. normal / saturated columns); non-finite or non-positive points
        are left out.
    floor : (label, error) or None
        A horizontal line (e.g. the Cramér-Rao lower bound), px.
    """
    fig = _figure((7.5, 4.6))
    ax = fig.add_subplot()
    markers = "os^Dv"
    labelled: list[tuple[str, float, float]] = []
    for i, (label, points) in enumerate(series.items()):
        pts = [(n, t, e) for n, t, e in points if positive(t) and positive(e)]
        if not pts:
            continue
        t = np.array([p[1] for p in pts])
        e = np.array([p[2] for p in pts])
        ax.scatter(t, e, marker=markers[i % len(markers)], s=30, label=label, zorder=3)
        if i == 0:
            labelled = pts
            front = pareto_front(t, e)
            ax.step(t[front], e[front], where="post", color="0.4", lw=1.0, label=f"Pareto front ({label})")
    if floor is not None and positive(floor[1]):
        ax.axhline(floor[1], color="#d62728", ls="--", lw=1.0, label=f"{floor[0]} = {floor[1]:.4f} px")
    ax.set_xscale("log")
    ax.set_yscale("log")
    _plain_log_labels(ax, x=True, y=True)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3, which="both")
    _legend(ax, fontsize=8)
    if labelled:
        place_labels(ax, [(t, e) for _, t, e in labelled], [n for n, _, _ in labelled])
    return fig


def sigma_calibration(series: Mapping[str, Sequence[Mapping[str, float]]], *, title: str = "") -> Figure:
    """Predicted 1-sigma height uncertainty against the measured error, binned by sigma.

    Parameters
    ----------
    series : dict of label -> list of bins
        ``scan_scores.json`` ``["uncertainty"]["binned"]`` per extractor: each bin's ``sigma_mm``
        (median predicted sigma), ``rms_error_mm`` (measured) and ``within_2sigma``.

    A calibrated model puts every bin on the diagonal (rms error = sigma); above it the model is
    optimistic, below it pessimistic.
    """
    fig = _figure((6.8, 4.6))
    ax = fig.add_subplot()
    lo, hi = math.inf, 0.0
    for i, (label, bins) in enumerate(series.items()):
        pts = [(b.get("sigma_mm"), b.get("rms_error_mm")) for b in bins]
        pts = [(s, e) for s, e in pts if positive(s) and positive(e)]
        if not pts:
            continue
        s, e = np.array(pts).T
        ax.plot(s, e, marker="os^Dv"[i % 5], ms=4, lw=1.0, label=label)
        lo, hi = min(lo, s.min(), e.min()), max(hi, s.max(), e.max())
    if hi > 0:
        line = np.array([lo / 1.5, hi * 1.5])
        ax.plot(line, line, color="0.5", ls="--", lw=1.0, label="calibrated: rms error = sigma")
        ax.fill_between(line, line / 2, line * 2, color="0.85", alpha=0.5, lw=0, label="within a factor 2")
        ax.set_xscale("log")
        ax.set_yscale("log")
        _plain_log_labels(ax, x=True, y=True)
    ax.set_xlabel("predicted sigma (mm, median of the bin)")
    ax.set_ylabel("measured rms |error| (mm)")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3, which="both")
    _legend(ax, fontsize=8, loc="upper left")
    return fig


def _plain_log_labels(ax, *, x: bool = False, y: bool = False) -> None:
    """Decimal ticks at 1, 2, 5 per decade (0.05, 0.1, 0.2) on log axes instead of powers of ten."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    for on, axis in ((x, ax.xaxis), (y, ax.yaxis)):
        if on:
            axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
            axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
            axis.set_minor_formatter(NullFormatter())


def positive(v) -> bool:
    """True for a finite number > 0 (a point a log axis can show)."""
    return v is not None and isinstance(v, int | float) and math.isfinite(v) and v > 0
