"""Charts of reports and benchmarks, drawn with matplotlib's Agg renderer (no display, no pyplot state).

Each function writes one PNG and returns its path. Figures are made with
``matplotlib.figure.Figure`` directly, so nothing depends on (or changes) pyplot's global backend
and several reports can be drawn in one process, also from threads.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping, Sequence

__all__ = ["scatter", "curves"]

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
