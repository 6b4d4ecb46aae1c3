"""Charts of reports and benchmarks, drawn with matplotlib's Agg renderer (no display, no pyplot state).

Each function writes one PNG and returns its path. Figures are made with
``matplotlib.figure.Figure`` directly, so nothing depends on (or changes) pyplot's global backend
and several reports can be drawn in one process, also from threads.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping, Sequence

__all__ = ["scatter", "curves", "bars", "matrix", "grasp_maps"]

SIZE = (6.4, 4.2)       # inches at DPI
DPI = 100


def _finite(v) -> bool:
    return v is not None and isinstance(v, (int, float)) and math.isfinite(float(v))


def _figure(title: str, xlabel: str, ylabel: str, ncols: int = 1, size=SIZE):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(size[0] * ncols, size[1]), dpi=DPI, layout="constrained")
    axes = fig.subplots(1, ncols, squeeze=False)[0]
    for ax in axes:
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    fig.suptitle(title)
    return fig, axes


def _save(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png")
    return path


def scatter(path, title: str, xlabel: str, ylabel: str, xs: Sequence, ys: Sequence[float],
            line: Sequence[float] | None = None, labels: Sequence[str] | None = None,
            means: tuple[Sequence, Sequence[float]] | None = None) -> Path:
    """Points ``(xs, ys)``; ``line`` (one value per point) as a step line, labelled "best so far";
    ``means`` ``(mx, my)`` as a line with rings, labelled "mean"; ``labels`` name the integer x
    positions of a categorical axis. Points whose y is missing or not finite are left out."""
    fig, (ax,) = _figure(title, xlabel, ylabel)
    pts = [(float(x), float(y)) for x, y in zip(xs, ys) if _finite(y)]
    if pts:
        ax.scatter([p[0] for p in pts], [p[1] for p in pts], s=22, color="tab:blue", label="trials", zorder=3)
    if line:
        seq = [(float(x), float(y)) for x, y in zip(xs, line) if _finite(y)]
        if seq:
            ax.step([p[0] for p in seq], [p[1] for p in seq], where="post", color="tab:red", label="best so far")
    if means is not None and len(means[0]):
        ax.plot([float(v) for v in means[0]], [float(v) for v in means[1]], "-o", color="tab:red", mfc="none",
                label="mean", zorder=4)
    if labels:
        ax.set_xticks(range(len(labels)), [str(v) for v in labels], rotation=30 if len(labels) > 4 else 0, ha="right"
                      if len(labels) > 4 else "center")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best", fontsize="small")
    return _save(fig, path)


def curves(path, title: str, xlabel: str, ylabel: str,
           panels: Mapping[str, Mapping[str, tuple[Sequence[float], Sequence[float], Sequence[float] | None,
                                                   Sequence[float] | None]]],
           band: bool = False, xticks: Sequence[float] | None = None, integer_x: bool = False,
           dodge: float = 0.0, ylim: tuple[float, float] | None = None) -> Path:
    """One line per series, in one or more side-by-side panels.

    ``panels`` maps a panel title to ``{series label: (xs, ys, lo, hi)}``; ``lo``/``hi`` (or
    ``None``) are drawn as error bars, or with ``band`` as a shaded band around the line. NaN
    bounds draw no bar at that point (e.g. one seed). ``integer_x``: ticks at whole numbers only (epochs). ``dodge``: series
    ``k`` of ``K`` is shifted by ``(k - (K - 1) / 2) · dodge`` along x, so that error bars at the same
    x do not hide each other. ``ylim``: the y range shown (e.g. ``(0, 1)`` for accuracies: bars and
    bands beyond it are cut at the frame).
    """
    import numpy as np

    fig, axes = _figure(title, xlabel, ylabel, ncols=max(1, len(panels)))
    colours = [f"C{i % 10}" for i in range(100)]
    for ax, (name, series) in zip(axes, panels.items()):
        if len(panels) > 1:
            ax.set_title(name)
        for k, (label, (xs, ys, lo, hi)) in enumerate(series.items()):
            x, y = np.asarray(xs, float) + (k - (len(series) - 1) / 2) * dodge, np.asarray(ys, float)
            c = colours[k]
            if band:
                ax.plot(x, y, "-", color=c, label=label)
                if lo is not None and hi is not None:
                    ax.fill_between(x, np.asarray(lo, float), np.asarray(hi, float), color=c, alpha=0.2, linewidth=0)
            else:
                err = None
                if lo is not None and hi is not None:
                    below, above = y - np.asarray(lo, float), np.asarray(hi, float) - y
                    err = np.nan_to_num(np.vstack([below, above]), nan=0.0)
                ax.errorbar(x, y, yerr=err, fmt="-o", ms=4, capsize=3, color=c, label=label)
        if xticks is not None:
            ax.set_xticks(list(xticks))
        elif integer_x:
            from matplotlib.ticker import MaxNLocator

            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        if ylim is not None:
            ax.set_ylim(*ylim)
        if series:
            ax.legend(loc="best", fontsize="small")
    return _save(fig, path)


def bars(path, title: str, ylabel: str | Sequence[str],
         panels: Sequence[tuple[str, Sequence[str], Mapping[str, Sequence[float]], Sequence[tuple[float, str, str]]]]) -> Path:
    """Grouped bars in one or more stacked panels ``[(panel title, groups, series, hlines)]``: one
    group of bars per ``groups`` entry, one bar per ``series`` label (``{label: one value per
    group}``), and ``hlines`` ``(y, label, linestyle)`` across the panel (e.g. a ceiling); ``ylabel``
    is one label for every panel or one per panel. Values that are missing or not finite draw no bar."""
    import numpy as np
    from matplotlib.figure import Figure

    panels = list(panels)
    width = max(SIZE[0], 1.1 * max(len(g) for _, g, _, _ in panels) + 2)
    fig = Figure(figsize=(width, SIZE[1] * len(panels)), dpi=DPI, layout="constrained")
    axes = fig.subplots(len(panels), 1, squeeze=False)[:, 0]
    ylabels = [ylabel] * len(panels) if isinstance(ylabel, str) else list(ylabel)
    for ax, (name, grp, ser, lines), yl in zip(axes, panels, ylabels):
        k = max(1, len(ser))
        w = 0.8 / k
        x = np.arange(len(grp), dtype=float)
        for i, (label, vals) in enumerate(ser.items()):
            v = np.array([float(t) if _finite(t) else np.nan for t in vals])
            ok = np.isfinite(v)
            ax.bar(x[ok] + (i - (k - 1) / 2) * w, v[ok], w, label=label, color=f"C{i % 10}")
        for y, label, style in lines:
            ax.axhline(float(y), color="tab:red", linestyle=style, linewidth=1.2, label=label)
        ax.set_xticks(x, [str(g) for g in grp], rotation=20 if len(grp) > 4 else 0, ha="right" if len(grp) > 4 else "center")
        ax.set_ylabel(yl)
        if name:
            ax.set_title(name)
        ax.grid(True, axis="y", alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize="small")
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def matrix(path, values, row_labels: Sequence[str], col_labels: Sequence[str], title: str = "",
           xlabel: str = "predicted", ylabel: str = "true") -> Path:
    """A matrix of counts (e.g. a confusion matrix, rows true, columns predicted): cells shaded by
    their share of the row, each cell's count written in it."""
    import numpy as np
    from matplotlib.figure import Figure

    m = np.asarray(values, float)
    rows = m.sum(1, keepdims=True)
    frac = np.where(rows > 0, m / np.maximum(rows, 1), 0.0)
    n_r, n_c = m.shape
    fig = Figure(figsize=(max(4.0, 0.55 * n_c + 2.5), max(3.5, 0.5 * n_r + 2)), dpi=DPI, layout="constrained")
    ax = fig.subplots()
    im = ax.imshow(frac, cmap="Blues", vmin=0.0, vmax=1.0)
    for i in range(n_r):
        for j in range(n_c):
            ax.text(j, i, f"{int(m[i, j])}" if float(m[i, j]).is_integer() else f"{m[i, j]:.2g}", ha="center", va="center",
                    fontsize="small", color="white" if frac[i, j] > 0.6 else "black")
    ax.set_xticks(range(n_c), [str(c) for c in col_labels], rotation=45 if n_c > 4 else 0, ha="right" if n_c > 4 else "center")
    ax.set_yticks(range(n_r), [str(r) for r in row_labels])
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    fig.colorbar(im, ax=ax, label="share of the row")
    if title:
        ax.set_title(title)
    return _save(fig, path)


def grasp_maps(path, overlay_rgb, maps: Mapping[str, "object"], grasps=None, title: str = "") -> Path:
    """The grasps (``overlay_rgb``: an ``(H, W, 3)`` RGB picture of them) beside the maps they were
    decoded from (``maps``: ``quality``, ``angle`` in radians, ``width`` in pixels, ``(H, W)`` each),
    each map coloured on its own data range with a colour bar; the grasp centres (``grasps`` rows
    ``(cx, cy, ...)``) are marked on the maps."""
    import numpy as np

    from matplotlib.figure import Figure

    shown = [("quality", "quality (score of a grasp centred here)", "viridis"), ("angle", "angle (degrees)", "twilight"),
             ("width", "width (pixels)", "magma")]
    shown = [s for s in shown if s[0] in maps]
    fig = Figure(figsize=(4.0 * (1 + len(shown)), 4.2), dpi=DPI, layout="constrained")
    axes = fig.subplots(1, 1 + len(shown), squeeze=False)[0]
    axes[0].imshow(overlay_rgb)
    axes[0].set_title("grasps (best first)")
    g = np.zeros((0, 2)) if grasps is None or not np.size(grasps) else np.asarray(grasps, np.float64).reshape(len(grasps), -1)
    for ax, (key, label, cmap) in zip(axes[1:], shown):
        m = np.asarray(maps[key], np.float64)
        if key == "angle":
            m = np.degrees(m)
        finite = m[np.isfinite(m)]
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        if key == "angle":
            lo, hi = -90.0, 90.0             # the angle wraps: its full range, so one colour is one direction
        image = ax.imshow(m, cmap=cmap, vmin=lo, vmax=hi if hi > lo else lo + 1e-6)
        bar = fig.colorbar(image, ax=ax, shrink=0.8)
        bar.set_label(f"{lo:.3g} .. {hi:.3g}")
        ax.set_title(label)
        if len(g):
            ax.scatter(g[:, 0], g[:, 1], s=30, facecolors="none", edgecolors="red", linewidths=1.2)
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    if title:
        fig.suptitle(title)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path
