"""``zoo sweep report``: a study -> ``report.md`` (trials table, best configuration, tests), PNG plots
and ``trials.csv`` (one row per trial: number, state, configuration, parameters, the metric,
convergence, every final validation and test figure, run directory, the trial of another study it
reuses).

Plots are drawn with matplotlib (Agg, :mod:`zoo.charts`): the optimisation history (metric per
trial and the best so far) and, per parameter, parameter vs metric. Repeat and grid studies whose
trials tested their best checkpoint (spec ``test: true``) also get the seed study of
:mod:`zoo.sweep.seeds`, written by the report plug-in of the trials' thread
(:mod:`zoo.sweep.plugins`): test figures per configuration over seeds, paired tests on the same test
items, the spec's claims, learning curves and the thread's own figures.

A study's run folders may move with its spec (a study's records copied to another machine or
checkout): a trial whose recorded run folder is gone is read from ``<spec dir>/runs/<study>/trial-NNNN``
(a trial reused from another study from the recorded folder's last two parts under ``<spec dir>/runs/``,
the study that ran it) when that folder exists; the storage itself is not changed (:func:`locate_runs`).
"""
from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path

from zoo.charts import scatter
from zoo.provenance import commits_section
from zoo.stats import compare_groups
from zoo.sweep.seeds import learning_curve, seed_study_section

__all__ = ["write_report", "plot_points", "grid_table", "locate_runs"]

def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def plot_points(path: Path, title: str, xlabel: str, ylabel: str, xs: list, ys: list[float],
                line: list[float] | None = None, labels: list[str] | None = None,
                means: tuple[list, list[float]] | None = None) -> Path:
    """Scatter of ``(xs, ys)`` (matplotlib, Agg), written as a PNG to ``path``.

    ``line`` (one value per point) is drawn as a step line (e.g. the best value so far);
    ``means`` ``(mx, my)`` as a line with rings (e.g. the mean per value); ``labels`` name
    the integer x positions of a categorical axis. Returns ``path``.
    """
    return scatter(path, title, xlabel, ylabel, xs, ys, line=line, labels=labels, means=means)


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


def locate_runs(trials, spec, study: str | None = None) -> list:
    """``trials`` (of study ``study``, by default the spec's) with each recorded run folder that no
    longer exists replaced, in memory, by the one next to ``spec`` where that exists: a trial's own
    folder ``<spec dir>/runs/<study>/<folder>`` (else under the recorded parent's name); a trial
    reused from another study (``reused_from``) keeps the folder of the study that ran it,
    ``<spec dir>/runs/<recorded parent>/<folder>`` (else ``runs/<reused_from study>/<folder>``),
    never this study's folder of the same trial number. A trial's ``test_items`` path moves with
    it. Trials are copies: the storage is unchanged."""
    import copy

    if spec is None:
        return list(trials)
    study = study or spec.study
    out = []
    for t in trials:
        old = t.user_attrs.get("run_dir")
        if old and not Path(old).is_dir():
            name, parent = Path(old).name, Path(old).parent.name
            source = t.user_attrs.get("reused_from")
            owners = [parent, source.get("study")] if isinstance(source, dict) else [study, parent]
            found = next((c for c in (spec.root / "runs" / o / name for o in dict.fromkeys(owners) if o) if c.is_dir()), None)
            if found is not None:
                t = copy.deepcopy(t)
                t.user_attrs["run_dir"] = str(found)
                items = t.user_attrs.get("test_items")
                if items and not Path(items).is_file():
                    t.user_attrs["test_items"] = str(found / Path(items).name)
        out.append(t)
    return out


def write_report(study, out_dir: Path, spec=None) -> Path:
    """Write ``out_dir/report.md`` and the PNGs; returns the path of ``report.md``."""
    from optuna.trial import TrialState

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    trials = locate_runs(study.get_trials(deepcopy=False), spec)
    metric = spec.metric if spec else "value"
    maximize = study.direction.name.lower() == "maximize"
    params = sorted({k for t in trials for k in t.params})

    def value(t):
        if t.state == TrialState.COMPLETE:
            return t.value
        if t.state == TrialState.PRUNED and t.intermediate_values:
            return t.intermediate_values[max(t.intermediate_values)]
        return None

    lines = [f"# Sweep report: {study.study_name}", ""]
    if spec is not None:
        lines += [f"Spec: `{spec.path}` · metric `{spec.metric}` ({spec.direction}) · sampler `{spec.sampler['type']}` · "
                  f"target {spec.n_target()} trials", ""]
    counts = {s.name: sum(t.state == s for t in trials) for s in TrialState}
    lines += ["States: " + ", ".join(f"{k.lower()} {v}" for k, v in counts.items() if v), ""]
    reused = [t for t in trials if t.user_attrs.get("reused_from")]
    if reused:
        lines += [f"Reused: {len(reused)} trials are complete trials of another study with the same composed configuration "
                  "(spec `reuse`), recorded here and not run again: " + ", ".join(
                      f"{t.number} = {t.user_attrs['reused_from']['study']} #{t.user_attrs['reused_from']['trial']}" for t in reused) + ".", ""]
    lines += ["## Trials", "", "| number | " + " | ".join(params) + f" | {metric} | state |",
              "|---:|" + "---|" * len(params) + "---:|---|"]
    names = spec.config_names() if spec is not None and spec.sampler["type"] == "repeat" else None

    def cell(t, p):
        v = t.params.get(p, "")
        if p == "config" and names is not None and isinstance(v, int) and 0 <= v < len(names):
            return names[v]
        return _fmt(v)

    for t in trials:
        v = value(t)
        cells = [cell(t, p) for p in params]
        vtxt = "" if v is None else f"{v:.4f}"
        if t.state == TrialState.FAIL and t.user_attrs.get("error"):
            vtxt = t.user_attrs["error"].replace("|", "/")[:80]
        lines.append(f"| {t.number} | " + " | ".join(cells) + f" | {vtxt} | {t.state.name} |")
    lines.append("")
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    if complete:
        best = study.best_trial
        lines += ["## Best configuration", "", f"Trial {best.number}: {metric} = {best.value:.4f}", "",
                  "```json", json.dumps(best.user_attrs.get("config", best.params), indent=2, default=str), "```", "",
                  f"Run directory: `{best.user_attrs.get('run_dir', '')}`", ""]
        if best.user_attrs.get("overrides"):
            lines += [f"Reproduce: `zoo {spec.verb if spec is not None else 'fit'} " + " ".join(o for o in best.user_attrs["overrides"] if not o.startswith("run_dir=")) + "`", ""]
    else:
        lines += ["## Best configuration", "", "No trial completed.", ""]

    # plots
    done = [t for t in trials if value(t) is not None]
    ys = [value(t) for t in done]
    best_so_far, cur = [], None
    for t, y in zip(done, ys):
        if t.state == TrialState.COMPLETE:
            cur = y if cur is None else (max(cur, y) if maximize else min(cur, y))
        best_so_far.append(cur)
    pngs = ["history.png"]
    plot_points(out_dir / "history.png", f"{study.study_name}: optimisation history", "trial", metric,
          [t.number for t in done], ys, line=best_so_far)
    for p in params:
        vals = [t.params.get(p) for t in done]
        numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals if v is not None)
        if p == "config" and spec is not None and spec.sampler["type"] == "repeat":
            xs, labels = vals, spec.config_names()      # the configurations by name, at their index
        elif numeric:
            xs, labels = vals, None
        else:
            cats = sorted({str(v) for v in vals})
            xs, labels = [cats.index(str(v)) for v in vals], cats
        name = f"param_{_safe(p)}.png"
        plot_points(out_dir / name, f"{p} vs {metric}", p, metric, xs, ys, labels=labels)
        pngs.append(name)
    lines += ["## Plots", ""] + [f"![{n}]({n})" for n in pngs] + [""]

    if spec is not None and spec.sampler["type"] == "grid":
        lines += grid_table(complete, metric)
    if spec is not None and spec.sampler["type"] == "repeat":
        lines += _repeat_section(spec, complete)
    if spec is not None and spec.sampler["type"] in ("repeat", "grid"):
        lines += seed_study_section(spec, complete, out_dir)
    code_lines, code_summary, code_warning = commits_section({t.number: t.user_attrs.get("run_dir") for t in trials})
    lines += code_lines                 # the commits the trials ran at (their provenance.json)
    print(f"zoo sweep report: {code_summary}")
    if code_warning:
        print(f"zoo sweep report: warning: {code_warning}", file=sys.stderr)
    write_trials_csv(out_dir / "trials.csv", trials, params, metric, value, cell, maximize)
    (out_dir / "report.md").write_text("\n".join(lines))
    return out_dir / "report.md"


def write_trials_csv(path: Path, trials, params: list[str], metric: str, value, cell, maximize: bool = True) -> Path:
    """One row per trial: number, state, each parameter (a repeat study's configuration by name),
    the metric (the trial's objective: its value at the last validation), ``best_<metric>`` and
    ``best_epoch`` (the best validation value over the run's epochs, by the study's direction, and the
    epoch it came at, from ``RUN/logs/metrics.csv``: the value the tested checkpoint was chosen by),
    ``converged`` / ``stopped_epoch`` / ``epochs`` where the trial recorded them, every scalar of its
    final validation and test figures, the run directory and the error of a failed trial."""
    scalars: list[str] = []
    for t in trials:
        for group in ("val", "test"):
            for k, v in (t.user_attrs.get(group) or {}).items():
                if isinstance(v, (int, float)) and k not in scalars and k != metric:
                    scalars.append(k)
    best_key = f"best_{metric}"
    fields = ["number", "state", *params, metric, best_key, "best_epoch", "converged", "stopped_epoch", "epochs", *scalars,
              "run_dir", "reused_from", "error"]
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        for t in trials:
            figures = {**(t.user_attrs.get("val") or {}), **(t.user_attrs.get("test") or {})}
            v = value(t)
            curve = learning_curve(t, metric)
            best = (max if maximize else min)(curve, key=lambda ev: ev[1]) if curve else None
            w.writerow({"number": t.number, "state": t.state.name, **{p: cell(t, p) for p in params},
                        metric: "" if v is None else f"{v:.6g}",
                        best_key: "" if best is None else f"{best[1]:.6g}", "best_epoch": "" if best is None else best[0],
                        **{k: t.user_attrs.get(k, "") for k in ("converged", "stopped_epoch", "epochs")},
                        **{k: (f"{figures[k]:.6g}" if isinstance(figures.get(k), float) else figures.get(k, "")) for k in scalars},
                        "run_dir": t.user_attrs.get("run_dir", ""), "error": t.user_attrs.get("error", ""),
                        "reused_from": "{study}#{trial}".format(**t.user_attrs["reused_from"]) if t.user_attrs.get("reused_from") else ""})
    return path


def _repeat_section(spec, complete) -> list[str]:
    groups: dict[str, list[float]] = {}
    for i, cfg in enumerate(spec.sampler["configs"]):
        label = cfg.get("name") or " ".join(f"{k}={v}" for k, v in cfg.items()) or f"config {i}"
        vals = [t.value for t in complete if t.params.get("config") == i]
        if vals:
            groups[label] = vals
    lines = ["## Statistical test", ""]
    if len(groups) < 2:
        return lines + ["Fewer than two configurations have completed trials; no test.", ""]
    res = compare_groups(groups)
    lines += ["| configuration | n | mean | Shapiro–Wilk p |", "|---|---:|---:|---:|"]
    for k in groups:
        sp = res["shapiro"][k]
        lines.append(f"| {k} | {res['n'][k]} | {res['mean'][k]:.4f} | {'n/a' if sp is None else f'{sp:.4f}'} |")
    name = "one-way ANOVA" if res["test"] == "anova" else "Kruskal–Wallis"
    stat = "F" if res["test"] == "anova" else "H"
    why = "every group passes Shapiro–Wilk (alpha 0.05)" if res["normal"] else "normality not shown for every group (Shapiro–Wilk alpha 0.05, n >= 3)"
    lines += ["", f"Test: **{name}** ({why}): {stat} = {res['statistic']:.4f}, p = {res['p']:.4g}", ""]
    return lines


def grid_table(complete, metric: str, seed_key: str = "seed") -> list[str]:
    """The ablation table of a grid study: one row per grid point (seeds pooled), the objective's
    mean ± standard deviation over seeds, and the mean of every other validation metric the trials
    logged (e.g. rectangle accuracy as the IoU and angle thresholds tighten)."""
    import numpy as np

    rows: dict[tuple, list] = {}
    for t in complete:
        key = tuple(sorted((k, v) for k, v in t.params.items() if k != seed_key))
        rows.setdefault(key, []).append(t)
    if not rows:
        return []
    extra = sorted({k for ts in rows.values() for t in ts for k in (t.user_attrs.get("val") or {}) if k != metric})
    names = [k for k, _ in next(iter(rows))]
    lines = ["## Grid table", "", f"Seeds pooled per row; `{metric}` as mean ± standard deviation, other columns are means.", "",
             "| " + " | ".join(names + ["n", metric] + extra) + " |", "|" + "---|" * len(names) + "---:|" * (2 + len(extra))]
    for key, ts in sorted(rows.items(), key=lambda kv: str(kv[0])):
        vals = np.array([t.value for t in ts], float)
        cell = f"{vals.mean():.4f} ± {vals.std(ddof=1):.4f}" if len(vals) > 1 else f"{vals.mean():.4f}"
        means = []
        for k in extra:
            xs = [float(t.user_attrs["val"][k]) for t in ts if k in (t.user_attrs.get("val") or {})]
            means.append(f"{np.mean(xs):.4f}" if xs else "")
        lines.append("| " + " | ".join([_fmt(v) for _, v in key] + [str(len(ts)), cell] + means) + " |")
    return lines + [""]
