"""The seed-study part of ``zoo sweep report``: the rows of a study over seeds, and the thread plug-in that tests them.

For a ``repeat`` study (rows: the sampler's configurations, labelled by their ``name``) or a
``grid`` study (rows: grid points, seeds pooled), :func:`seed_study_section` hands the rows
(:func:`study_rows`) to the report plug-in of the thread whose test results the trials recorded
(:func:`zoo.sweep.plugins.plugin_for`): the planar one (:mod:`zoo.planar.report`: rectangle
accuracy over seeds on the same images, the claims by a two-level bootstrap over seeds then images,
Holm-adjusted, with :mod:`zoo.sim.report`'s simulated success) or the task-oriented grasping one
(:mod:`zoo.tog.report`: grouped mAPs, a bootstrap over test instances). This module keeps what is
the same for every thread, which the plug-in gets as a :class:`~zoo.sweep.plugins.ReportKit`: a
trial's seed, how many of a row's trials converged, a claim's verdict from a bootstrap result
(:func:`claim_verdict`), and the ``## Curves`` section, whose ``learning_curves.png`` is the spec's
metric per epoch (each trial's ``logs/metrics.csv``), the mean over a row's seeds with a ±1 sd band
(a run stopped on the plateau is held at its last value up to the row's longest run), followed by the
thread's own figures.

The names that moved to the plug-ins (``read_items``, ``claim_verdicts``, ``seed_note``, ``sim_section``,
``TEST_COLUMNS``, ``CLAIM_HEADER``, ...) are still found here for one release, with a DeprecationWarning.
"""
from __future__ import annotations

import csv
import importlib
import math
from pathlib import Path

import numpy as np

from zoo.charts import curves
from zoo.moved import moved
from zoo.sweep.plugins import ReportKit, plugin_for, supplements

__all__ = ["seed_study_section", "study_rows", "learning_curve", "claim_verdict", "curves_section", "ALPHA"]

ALPHA = 0.05            # a claim's verdict: its (Holm-adjusted) p below this


def study_rows(spec, complete) -> list[tuple[str, list]]:
    """``[(label, trials)]``: a repeat study's configurations (in the spec's order, by ``name``) or a
    grid study's points (seeds pooled, in sorted order); rows without a completed trial are left out."""
    if spec.sampler["type"] == "repeat":
        names = spec.config_names()
        rows = [(names[i], [t for t in complete if t.params.get("config") == i]) for i in range(len(names))]
        return [(k, ts) for k, ts in rows if ts]
    groups: dict[tuple, list] = {}
    for t in complete:
        key = tuple(sorted((k, v) for k, v in t.params.items() if k != "seed"))
        groups.setdefault(key, []).append(t)
    return [(" ".join(f"{k}={v}" for k, v in key) or "all", ts) for key, ts in sorted(groups.items(), key=lambda kv: str(kv[0]))]


def _seed(t):
    if "seed" in t.params:
        return t.params["seed"]
    return (t.user_attrs.get("config") or {}).get("seed", t.number)


def _converged(ts) -> str:
    known = [t.user_attrs["converged"] for t in ts if "converged" in t.user_attrs]
    return "n/a" if not known else f"{sum(bool(v) for v in known)}/{len(known)}"


def learning_curve(t, metric: str) -> list[tuple[int, float]]:
    """``[(epoch, value)]`` of ``metric`` in the trial's CSV log (``RUN/logs/metrics.csv``), one per epoch (the last)."""
    run = Path(t.user_attrs.get("run_dir", ""))
    path = run / "logs" / "metrics.csv"
    if not path.is_file():
        found = sorted(run.glob("**/metrics.csv")) if run.is_dir() else []
        if not found:
            return []
        path = found[0]
    per_epoch: dict[int, float] = {}
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            v, e = r.get(metric), r.get("epoch")
            if v not in (None, "") and e not in (None, ""):
                per_epoch[int(float(e))] = float(v)
    return sorted(per_epoch.items())


def claim_verdict(r: dict, margin: float | None = None, alpha: float = ALPHA) -> str:
    """A claim's verdict from a bootstrap result (:func:`zoo.tog.report.instance_bootstrap`,
    :func:`zoo.stats.two_level_bootstrap`): ``a > b`` (no ``margin``) or ``a ≥ b − margin`` by the
    two-sided p against ``a − b = −margin`` (the result's ``null``; 0 without a margin), its Holm-adjusted
    ``p_holm`` where the result has one: below ``alpha``, supported when ``a − b`` lies above the null,
    contradicted when below. A margin claim whose result was not tested against its margin (no
    matching ``null``) is judged by the interval (its lower end above ``−margin``: supported; its
    upper end below: contradicted)."""
    p = r.get("p_holm", r.get("p", math.nan))
    if not math.isfinite(p):
        return "not compared: undefined mAP"
    tested = "Holm p" if "p_holm" in r else "p"
    null = 0.0 if margin is None else -float(margin)
    if margin is not None and r.get("null") is not None and abs(r["null"] - null) < 1e-12:
        if p < alpha:
            return f"supported (a − b > −{margin:g})" if r["diff"] > null else f"contradicted (a − b < −{margin:g})"
        return f"not shown ({tested} ≥ {alpha} against −{margin:g})"
    if margin is not None:
        if r["lo"] > -margin:
            return f"supported (a − b > −{margin:g})"
        if r["hi"] < -margin:
            return f"contradicted (a − b < −{margin:g})"
        return f"not shown (interval reaches −{margin:g})"
    if p < alpha:
        return "supported (a > b)" if r["diff"] > 0 else "contradicted (b > a)"
    return f"not shown ({tested} ≥ {alpha})"


def seed_study_section(spec, complete, out_dir: Path) -> list[str]:
    """The report's seed-study sections, written by the plug-in of the trials' thread (see the module
    docstring); ``[]`` when no plug-in reports them (or when no trial was tested)."""
    rows = study_rows(spec, complete)
    out_dir = Path(out_dir)
    plugin = plugin_for(t for _, ts in rows for t in ts)
    if plugin is None:
        return []
    kit = ReportKit(seed_of=_seed, converged=_converged, claim_verdict=claim_verdict,
                    curves=lambda rs, figures: curves_section(_learning_curves(spec, rs, out_dir) + list(figures)),
                    supplements=lambda rs: supplements(plugin.thread, rs, out_dir))
    return plugin.section(spec, rows, out_dir, kit)


def curves_section(figures: list[tuple[str, str]]) -> list[str]:
    """``## Curves``: the notes of ``figures`` (``[(png name, note)]``, drawn in the report's folder),
    then the pictures; ``[]`` without a figure."""
    if not figures:
        return []
    return ["## Curves", "", *(note for _, note in figures), ""] + [f"![{n}]({n})" for n, _ in figures] + [""]


def _learning_curves(spec, rows, out_dir: Path) -> list[tuple[str, str]]:
    """``learning_curves.png`` (the spec's metric per epoch, mean ± 1 sd over each row's seeds) drawn
    into ``out_dir``: ``[(png, note)]``, ``[]`` when no trial logged the metric."""
    series = {}
    for k, ts in rows:
        per_epoch: dict[int, list[float]] = {}
        trial_curves = [(t, learning_curve(t, spec.metric)) for t in ts]
        last = max((c[-1][0] for _, c in trial_curves if c), default=-1)
        for t, c in trial_curves:
            if c and t.user_attrs.get("converged") and c[-1][0] < last:
                # a run stopped on the plateau keeps its last value, so the row's mean is over all its seeds
                c = c + [(e, c[-1][1]) for e in range(c[-1][0] + 1, last + 1)]
            for e, v in c:
                per_epoch.setdefault(e, []).append(v)
        if per_epoch:
            es = sorted(per_epoch)
            m = np.array([np.mean(per_epoch[e]) for e in es])
            sd = np.array([np.std(per_epoch[e], ddof=1) if len(per_epoch[e]) > 1 else 0.0 for e in es])
            series[f"{k} (n={len(ts)})"] = ([e + 1 for e in es], m, m - sd, m + sd)
    if not series:
        return []
    unit = all(0 <= v <= 1 for _, m, _, _ in series.values() for v in m)
    curves(out_dir / "learning_curves.png", f"{spec.study}: {spec.metric} per epoch (mean ± 1 sd over seeds)",
           "epoch", spec.metric, {"": series}, band=True, integer_x=True, ylim=(-0.02, 1.02) if unit else None)
    return [("learning_curves.png", "Learning curves: a run stopped on the plateau is held at its last value up to its "
                                    "row's longest run, so each row's mean is over all its seeds.")]


# -- the names that moved to the thread plug-ins: found here for one release ----------------------
def _planar_claim_verdicts(claims, results, alpha=ALPHA):
    return importlib.import_module("zoo.planar.report").claim_verdicts(claims, results, claim_verdict, alpha)


#: old name -> (module, name there); a callable stands for an adapter of the old signature
MOVED = {**{n: ("zoo.planar.report", n) for n in ("read_items", "seed_note", "TEST_COLUMNS", "N_BOOT", "CLAIM_HEADER", "IOUS")},
         "claim_verdicts": ("zoo.planar.report", _planar_claim_verdicts),
         **{n: ("zoo.sim.report", n) for n in ("sim_section", "SIM_CSV", "SIM_COLUMNS")}}


def __getattr__(name: str):
    return moved(__name__, MOVED, name)
