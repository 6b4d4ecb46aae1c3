"""The task-oriented grasping (TOG) report plug-in of ``zoo sweep report``: grouped mAPs over seeds, paired over
test instances.

Registered by name in :data:`zoo.registry.REPORTS` and loaded by :mod:`zoo.sweep.plugins` (this module
imports nothing of zoo.sweep; :func:`section` gets zoo.sweep's generic helpers as ``kit``). It reports the
studies whose trials tested TOG checkpoints (:func:`recognises`: grouped mAPs among their test metrics or a
per-grasp ``test_items.csv``).

For a ``repeat`` (or ``grid``) study of TOG trials that tested their best checkpoint (spec
``test: true``: each trial's ``test`` metrics and the per-grasp ``test_items.csv`` of
:class:`zoo.callbacks.TOGTestItems`), :func:`section` writes:

- **Test mAP over seeds**: per row, mean ± sd and the 95% Student-t interval over its seeds of
  the test instance / class / task mAP (Murali et al., 2020), with TaskGrasp's Stage-2 variants
  (``*_map_stage2``, ``*_map_all``) and the affordance quality of :mod:`zoo.metrics.affordance`
  (``affordance_ap``, ``affordance_peak_dist``, ``affordance_peak_hit``) when the trials logged them.
- **Claims** (the spec's ``claims``; metric ``instance_map`` ... or a Stage-2 variant) and the
  **paired comparisons** of every two rows on instance mAP: a paired bootstrap over the test
  *instances* (:func:`instance_bootstrap`): each resample draws the instances with replacement,
  the same draw for every trial, and recomputes each trial's mAP on the drawn instances (an
  instance drawn twice counts twice: its AP twice in the instance mAP, its grasps twice in its
  class's and task's AP, :func:`zoo.metrics.grouped_map.resampled_grouped_map`); the statistic is
  the difference of the two rows' seed means. The test a verdict uses has two levels: each
  resample also draws each row's seeds (paired by seed where the rows' seeds match), so the interval
  covers retraining; the instance-only bootstrap stays beside it as the test of these trained
  networks. The claims' p's are Holm-adjusted as one family (:func:`zoo.stats.holm`) and a verdict
  uses the adjusted p. Rows are compared only when their trials were
  tested on the same instances (``data.test_seed`` pins the benchmark and the test fold; rows
  on complete and partial views of the same instances compare).

A claim may carry ``margin`` (an mAP difference): it then claims ``a ≥ b − margin`` ("``a`` at
most ``margin`` worse than ``b``"), tested against ``a − b = −margin``: supported when the adjusted p
is below alpha and ``a − b`` lies above ``−margin`` (the verdict: ``kit.claim_verdict``,
:func:`zoo.sweep.seeds.claim_verdict`).
"""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from zoo.errors import ConfigError, DataError
from zoo.metrics.grouped_map import resampled_grouped_map
from zoo.stats import holm, mean_interval, seed_multisets, seed_weights, shifted_p

__all__ = ["THREAD", "CLAIM_EXAMPLES", "recognises", "claim_metric", "section", "TOG_FIELDS", "MAP_METRICS", "N_BOOT",
           "is_tog_items", "read_tog_items", "trial_maps", "instance_bootstrap", "bootstrap_draws", "tog_section", "tog_metric"]

THREAD = "tog"
CLAIM_EXAMPLES = ("instance_map",)

#: the columns of a TOG test_items.csv that this module reads
TOG_FIELDS = ("instance_id", "class_name", "task_name", "score", "label")
MAP_METRICS = tuple(f"{g}_map{v}" for v in ("", "_stage2", "_all") for g in ("instance", "class", "task"))
AFFORDANCE = (("affordance AP", "affordance_ap", 1.0, "{:.3f}"), ("peak dist (mm)", "affordance_peak_dist", 1000.0, "{:.1f}"),
              ("peak on part", "affordance_peak_hit", 1.0, "{:.3f}"))
N_BOOT = 2000           # resamples of the instances (numpy default_rng(0))
ALPHA = 0.05


def tog_metric(metric: str) -> bool:
    """Whether ``metric`` names a TOG test mAP a claim can test: ``instance_map``, ``class_map``,
    ``task_map`` or one of their ``_stage2`` / ``_all`` variants."""
    return metric in MAP_METRICS


def claim_metric(metric: str) -> bool:
    """Whether a spec's claim may name ``metric`` (:func:`tog_metric`)."""
    return tog_metric(metric)


def is_tog_items(path) -> bool:
    """Whether the CSV at ``path`` is a TOG per-grasp ``test_items.csv`` (has :data:`TOG_FIELDS`)."""
    try:
        with open(path, newline="") as f:
            header = next(csv.reader(f), [])
    except OSError:
        return False
    return all(k in header for k in TOG_FIELDS)


def recognises(t) -> bool:
    """Whether a trial tested a TOG checkpoint: its test logged grouped mAPs or its test_items.csv is
    per grasp (:class:`zoo.callbacks.TOGTestItems`)."""
    if "test/instance_map" in (t.user_attrs.get("test") or {}):
        return True
    path = t.user_attrs.get("test_items")
    return bool(path) and Path(path).is_file() and is_tog_items(path)


def read_tog_items(path) -> dict:
    """A TOG ``test_items.csv`` -> numpy columns ``instance``, ``class_name``, ``task_name`` (str),
    ``score`` (float), ``label`` (0/1), ``stage2`` (1/0, −1 unknown) and ``instances`` (the sorted
    distinct instance ids)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if rows and not all(k in rows[0] for k in TOG_FIELDS):
        raise DataError(str(path), f"not a TOG test_items.csv: needs columns {', '.join(TOG_FIELDS)}")
    out = {"instance": np.array([r["instance_id"] for r in rows], dtype=object),
           "class_name": np.array([r["class_name"] for r in rows], dtype=object),
           "task_name": np.array([r["task_name"] for r in rows], dtype=object),
           "score": np.array([float(r["score"]) for r in rows], dtype=np.float64),
           "label": np.array([int(r["label"]) for r in rows], dtype=np.int64),
           "stage2": np.array([int(r["stage2"]) if r.get("stage2") not in (None, "") else -1 for r in rows], dtype=np.int64)}
    out["instances"] = sorted(set(out["instance"].tolist()))
    return out


def _codes(values: np.ndarray) -> np.ndarray:
    return np.unique(values, return_inverse=True)[1]


def _subset(items: dict, metric: str) -> tuple[dict, str]:
    """Entries a metric is computed over and its group: ``*_stage2`` keeps the Stage-2 pairs."""
    group = metric.split("_map")[0]
    if metric.endswith("_stage2"):
        keep = items["stage2"] == 1
        return {k: (v[keep] if isinstance(v, np.ndarray) else v) for k, v in items.items()}, group
    return items, group


def bootstrap_draws(instances: list[str], n_boot: int = N_BOOT, seed: int = 0) -> np.ndarray:
    """``(n_boot, len(instances))`` counts: how often each instance is drawn in each resample of the
    instances with replacement (``numpy.random.default_rng(seed)``)."""
    n = len(instances)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, size=(int(n_boot), n))
    counts = np.zeros((int(n_boot), n), dtype=np.int32)
    np.add.at(counts, (np.arange(int(n_boot))[:, None], idx), 1)
    return counts


def trial_maps(items: dict, metric: str, counts: np.ndarray | None = None, instances: list[str] | None = None) -> np.ndarray:
    """``metric`` (``instance_map`` ...) of one trial's items, ``(R,)`` under instance ``counts``
    ``(R, len(instances))`` (default: every instance once, ``R = 1``).

    Instance mAP: the count-weighted mean of the per-instance APs (instances with a positive);
    class / task mAP: the mean over groups of the AP of the entries repeated by their instance's
    count. ``_all`` is the unfiltered figure (the same as the plain name); ``_stage2`` keeps the
    Stage-2 object-task pairs. NaN where no group has a positive.
    """
    instances = list(items["instances"] if instances is None else instances)
    if counts is None:
        counts = np.ones((1, len(instances)), dtype=np.int32)
    sub, group = _subset(items, metric.replace("_all", ""))
    if len(sub["score"]) == 0:
        return np.full(counts.shape[0], np.nan)
    pos_of = {k: i for i, k in enumerate(instances)}
    missing = sorted(set(sub["instance"].tolist()) - set(pos_of))
    if missing:
        raise DataError("test_items.csv", f"instance {missing[0]!r} is not among the compared test instances")
    inst = np.array([pos_of[k] for k in sub["instance"]], dtype=np.int64)
    if group == "instance":
        ap = np.full(len(instances), np.nan)
        for i in np.unique(inst):
            m = inst == i
            ap[i] = resampled_grouped_map(sub["score"][m], sub["label"][m], np.zeros(int(m.sum()), np.int64),
                                          np.ones((1, int(m.sum())), np.int32))[0]
        has = np.isfinite(ap)
        c = counts[:, has].astype(np.float64)
        tot = c.sum(1)
        return np.divide(c @ ap[has], tot, out=np.full(len(tot), np.nan), where=tot > 0)
    key = "class_name" if group == "class" else "task_name"
    return resampled_grouped_map(sub["score"], sub["label"], _codes(sub[key]), counts[:, inst])


def instance_bootstrap(a: list[np.ndarray], b: list[np.ndarray], point_a: list[float], point_b: list[float],
                       level: float = 0.95, seeds_a: list | None = None, seeds_b: list | None = None,
                       null: float = 0.0, seed: int = 0) -> dict:
    """Paired bootstrap over instances of the difference of two rows' seed-mean mAPs.

    ``a`` / ``b``: per trial of each row, its mAP under the same ``R`` instance resamples
    (:func:`trial_maps` with :func:`bootstrap_draws`); ``point_a`` / ``point_b``: each trial's mAP on
    the test instances themselves. Returns ``{"a", "b", "diff", "lo", "hi", "p", "n_boot"}``: the
    seed means, ``diff = a − b``, the percentile interval at ``level`` of the resampled
    differences and the two-sided p ``(1 + #{|d* − diff| ≥ |diff|}) / (1 + R)`` (the shifted null;
    1 when ``diff`` is 0). Resamples in which a row's mAP is undefined (NaN) are left out.

    With ``seeds_a`` / ``seeds_b`` (each trial's seed) the bootstrap has two levels, as
    :func:`zoo.stats.two_level_bootstrap`: each resample also draws each row's trials with
    replacement (paired by seed when both rows have the same seeds: one draw for both,
    :func:`zoo.stats.seed_weights` with ``numpy.random.default_rng([seed, 1])``), and a row's value is
    the mean of its drawn trials' mAPs on the drawn instances, so the interval covers retraining.
    The result then also has ``paired``, ``multisets`` and ``seed_diffs`` (``{seed: a − b}`` of paired
    rows). ``p`` is against ``a − b = null`` (:func:`zoo.stats.shifted_p`).
    """
    if not a or not b:
        raise ConfigError("claims", "a row has no tested trial")
    extra: dict = {}
    if seeds_a is not None and seeds_b is not None:
        A, B = np.stack(a), np.stack(b)
        wa, wb, paired = seed_weights(np.random.default_rng([int(seed), 1]), A.shape[1], seeds_a, seeds_b)

        def weighted(M, W):
            ok = np.isfinite(M.T)
            num, den = (W * np.where(ok, M.T, 0.0)).sum(1), (W * ok).sum(1)
            return np.divide(num, den, out=np.full(len(den), np.nan), where=den > 0)

        da, db = weighted(A, wa), weighted(B, wb)
        k_a, k_b = len(seeds_a), len(seeds_b)
        extra = {"paired": paired, "multisets": seed_multisets(k_a) if paired else seed_multisets(k_a) * seed_multisets(k_b),
                 "seed_diffs": {int(s): float(point_a[i]) - float(point_b[list(seeds_b).index(s)])
                                for i, s in enumerate(seeds_a)} if paired else {}}
    else:
        da, db = np.nanmean(np.stack(a), 0), np.nanmean(np.stack(b), 0)
    if da.shape != db.shape:
        raise ConfigError("claims", f"the rows were resampled differently ({da.shape} against {db.shape})")
    d = da - db
    d = d[np.isfinite(d)]
    pa, pb = float(np.nanmean(point_a)), float(np.nanmean(point_b))
    diff = pa - pb
    if d.size == 0 or not math.isfinite(diff):
        return {"a": pa, "b": pb, "diff": diff, "lo": math.nan, "hi": math.nan, "p": math.nan, "n_boot": 0, "null": null, **extra}
    alpha = (1 - level) / 2
    lo, hi = (float(v) for v in np.quantile(d, [alpha, 1 - alpha]))
    return {"a": pa, "b": pb, "diff": diff, "lo": lo, "hi": hi, "p": shifted_p(d, diff, null), "n_boot": int(d.size),
            "null": float(null), **extra}


# -- the report section ---------------------------------------------------------------------------
def _items_path(t) -> Path | None:
    cands = [Path(t.user_attrs["test_items"])] if t.user_attrs.get("test_items") else []
    if t.user_attrs.get("run_dir"):
        cands.append(Path(t.user_attrs["run_dir"]) / "test_items.csv")
    return next((p for p in cands if p.is_file()), None)


def _value(t, items: dict | None, metric: str) -> float | None:
    test = t.user_attrs.get("test") or {}
    key = f"test/{metric}"
    if key in test and test[key] is not None and math.isfinite(float(test[key])):
        return float(test[key])
    variant = metric.endswith(("_stage2", "_all"))     # Stage-2 figures only where the items know the Stage-1 flags
    if items is not None and metric in MAP_METRICS and not (variant and not (items["stage2"] >= 0).any()):
        v = float(trial_maps(items, metric)[0])
        return v if math.isfinite(v) else None
    return None


def _cell(vals: list[float], scale: float = 1.0, fmt: str = "{:.3f}") -> str:
    if not vals:
        return "n/a"
    st = mean_interval([v * scale for v in vals])
    if st["n"] < 2:
        return fmt.format(st["mean"])
    return f"{fmt.format(st['mean'])} ± {fmt.format(st['sd'])} [{fmt.format(st['lo'])}, {fmt.format(st['hi'])}]"


def _p(p: float) -> str:
    return "n/a" if not math.isfinite(p) else (f"{p:.2g}" if p < 0.001 else f"{p:.3f}")


def _seed_diffs(r: dict) -> str:
    if not r.get("seed_diffs"):
        return "n/a (seeds differ)"
    return ", ".join(f"{v:+.3f}" for _, v in sorted(r["seed_diffs"].items()))


def _seed_note(ks) -> str:
    """What the rows' numbers of seeds allow a TOG claim to say (as :func:`zoo.sweep.seeds.seed_note`)."""
    ks = sorted({int(k) for k in ks})
    if not ks:
        return ""
    k = ks[0]
    if k < 2:
        return "A row with one seed has no seed spread to resample: the interval says nothing about retraining."
    return (f"With {k} seeds a row's seed level has only {seed_multisets(k)} distinct draws (multisets of {k} seeds); "
            f"the bootstrap's seed variance is {k - 1}/{k} of the sample variance, so with so few seeds the interval is, "
            f"if anything, too narrow. A claim supported here holds across these {k} retrainings and over instances like "
            f"these; a claim not shown is not shown equal: {k} seeds cannot tell the rows apart at this spread. More seeds "
            "(the spec's `sampler.seeds`; a resumed study runs only the missing trials) sharpen the seed level.")


def section(spec, rows: list[tuple[str, list]], out_dir, kit) -> list[str]:
    """The report's TOG seed-study sections (see the module docstring), the ``## Curves`` section of
    ``kit`` (the learning curves) last."""
    return tog_section(spec, rows, kit.seed_of, kit.converged, lambda rs: kit.curves(rs, []), kit.claim_verdict)


def tog_section(spec, rows: list[tuple[str, list]], seed_of, converged, charts, verdict) -> list[str]:
    """The report's TOG seed-study sections (see the module docstring).

    ``rows``: ``[(label, trials)]`` (:func:`zoo.sweep.seeds.study_rows`); ``seed_of(trial)``,
    ``converged(trials)``, ``charts(rows)`` (the learning curves' lines) and ``verdict(result, margin)``
    (a claim's verdict) are zoo.sweep's (:class:`zoo.sweep.plugins.ReportKit`).
    """
    items = {}
    for _, ts in rows:
        for t in ts:
            p = _items_path(t)
            if p is not None and is_tog_items(p):
                items[t.number] = read_tog_items(p)
    metrics = [m for m in MAP_METRICS if any(_value(t, items.get(t.number), m) is not None for _, ts in rows for t in ts)]
    if "instance_map_all" in metrics:        # TaskGrasp: *_all is the plain figure, named so beside *_stage2
        metrics = [m for m in metrics if not m.endswith("_map") or m + "_all" not in metrics]
    aff = [a for a in AFFORDANCE if any((t.user_attrs.get("test") or {}).get(f"test/{a[1]}") is not None for _, ts in rows for t in ts)]
    lines = ["## Test mAP over seeds", "",
             f"Test mAP of each trial's best checkpoint (chosen by `{spec.metric}` on validation), over seeds: mean ± sd "
             "[95% t interval of the mean]; `converged`: trials whose validation metric reached the plateau rule "
             "(`callbacks=study`) before max_epochs." + (" `_stage2`: TaskGrasp's Stage-2 object-task pairs only; "
                                                        "`_all`: every annotated grasp." if any("_stage2" in m for m in metrics) else "")
             + (" Affordance: the head's per-point prediction against the task-part labels of the synthetic benchmark "
                "(AP per sample, distance from its peak to the task part, share of peaks on the part; "
                "`zoo.metrics.affordance`)." if aff else ""), "",
             "| configuration | seeds | converged | " + " | ".join(metrics + [h for h, *_ in aff]) + " |",
             "|---|---:|---:|" + "---:|" * (len(metrics) + len(aff))]
    for k, ts in rows:
        cells = [_cell([v for v in (_value(t, items.get(t.number), m) for t in ts) if v is not None]) for m in metrics]
        for _, key, scale, fmt in aff:
            vals = [float((t.user_attrs.get("test") or {})[f"test/{key}"]) for t in ts
                    if (t.user_attrs.get("test") or {}).get(f"test/{key}") is not None]
            cells.append(_cell([v for v in vals if math.isfinite(v)], scale, fmt))
        lines.append(f"| {k} | {len(ts)} | {converged(ts)} | " + " | ".join(cells) + " |")
    lines.append("")
    unconverged = [(k, t) for k, ts in rows for t in ts if t.user_attrs.get("converged") is False]
    if unconverged:
        lines += ["Not converged (stopped at max_epochs): " + ", ".join(
            f"trial {t.number} ({k}, seed {seed_of(t)})" for k, t in unconverged) + ".", ""]

    # paired comparisons: rows whose trials all have items on one instance set
    sets = {}
    for k, ts in rows:
        its = [items.get(t.number) for t in ts]
        if its and all(it is not None for it in its) and len({tuple(it["instances"]) for it in its}) == 1:
            sets[k] = tuple(its[0]["instances"])
    draws = {s: bootstrap_draws(list(s)) for s in set(sets.values())}
    cache: dict[tuple[int, str], tuple[np.ndarray, float]] = {}

    def dist(t, metric):
        key = (t.number, metric)
        if key not in cache:
            s = sets_by_trial[t.number]
            cache[key] = (trial_maps(items[t.number], metric, draws[s], list(s)), float(trial_maps(items[t.number], metric)[0]))
        return cache[key]

    sets_by_trial = {t.number: sets[k] for k, ts in rows if k in sets for t in ts}
    trials_of = dict(rows)

    def compare(a, b, metric, null=0.0):
        """``(two-level result with the instance-only one under "item", "")`` or ``(None, why)``."""
        if a not in trials_of or b not in trials_of:
            return None, "not compared: a row has no completed trial"
        if a not in sets or b not in sets:
            return None, "not compared: a row lacks per-grasp test results of some trial, or its trials were tested on different instances"
        if sets[a] != sets[b]:
            return None, "not compared: the rows were tested on different instances"
        if len(sets[a]) < 2:
            return None, "not compared: fewer than 2 test instances"
        da, db = [dist(t, metric) for t in trials_of[a]], [dist(t, metric) for t in trials_of[b]]
        args = ([d for d, _ in da], [d for d, _ in db], [p for _, p in da], [p for _, p in db])
        two = instance_bootstrap(*args, seeds_a=[seed_of(t) for t in trials_of[a]], seeds_b=[seed_of(t) for t in trials_of[b]],
                                 null=null)
        return {**two, "item": instance_bootstrap(*args, null=null)}, ""

    ks = sorted({len(trials_of[k]) for k in sets})
    method = (f"**Two-level paired bootstrap** (the verdict's test; {N_BOOT} resamples): each resample draws the test "
              "instances with replacement (numpy seed 0; the same draw for every trial) and recomputes every trial's mAP "
              "on them, and draws each row's seeds with replacement (numpy seed [0, 1]; one draw for both rows where "
              "their seeds match: paired by seed); a row's value is the mean of its drawn trials. `a − b` is the "
              "difference of the rows' seed means with its 95% percentile interval and two-sided p of the shifted null, "
              "which cover retraining as well as the test instances; `seed-matched a − b`: the difference per seed. "
              "**Holm p**: the two-level p's of the spec's claims adjusted as one family by Holm's step-down method; a "
              f"verdict is `supported` / `contradicted` when its Holm p is below {ALPHA}, else `not shown`. A claim with a "
              "margin m claims a ≥ b − m: its p is against a − b = −m. **These networks**: the bootstrap over instances "
              "alone (the trials held fixed), which does not decide a verdict.")
    note = _seed_note(ks)
    if spec.claims:
        lines += ["## Claims", "", method, "", note, "",
                  "| claim | a | b | metric | instances | a | b | a − b [95% CI] | seed-matched a − b | p (seeds and instances) "
                  "| Holm p | 95% CI (these networks) | p (these networks) | verdict |",
                  "|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
        results = []
        for c in spec.claims:
            metric = c["metric"] if tog_metric(c["metric"]) else None
            if metric is None:
                results.append((None, "not compared: not a TOG mAP"))
                continue
            results.append(compare(c["a"], c["b"], metric, null=-(c.get("margin") or 0.0)))
        tested = [r for r, _ in results if r is not None and math.isfinite(r["p"])]
        for r, p_adj in zip(tested, holm([r["p"] for r in tested])):
            r["p_holm"] = p_adj
        for c, (r, why) in zip(spec.claims, results):
            if r is None:
                lines.append(f"| {c['name']} | {c['a']} | {c['b']} | {c['metric']} | | | | | | | | | | {why} |")
                continue
            margin = "" if c.get("margin") is None else f" (margin {c['margin']:g})"
            it = r["item"]
            lines.append(f"| {c['name']} | {c['a']} | {c['b']} | {c['metric']}{margin} | {len(sets[c['a']])} | "
                         f"{r['a']:.3f} | {r['b']:.3f} | {r['diff']:+.3f} [{r['lo']:+.3f}, {r['hi']:+.3f}] | {_seed_diffs(r)} | "
                         f"{_p(r['p'])} | {_p(r.get('p_holm', math.nan))} | [{it['lo']:+.3f}, {it['hi']:+.3f}] | {_p(it['p'])} | "
                         f"{verdict(r, c.get('margin'))} |")
        lines.append("")
    names = [k for k, _ in rows if k in sets]
    pairs = [(a, b) for i, a in enumerate(names) for b in names[i + 1:] if sets[a] == sets[b]]
    if pairs:
        lines += ["## Paired comparisons on instance mAP", "",
                  "As for the claims; these comparisons of every two rows are exploratory: no multiplicity adjustment, no verdict."
                  if spec.claims else f"{method} {note} No multiplicity adjustment.", "",
                  "| a | b | instances | a − b [95% CI] | p (seeds and instances) | p (these networks) |",
                  "|---|---|---:|---:|---:|---:|"]
        for a, b in pairs:
            r, why = compare(a, b, "instance_map")
            if r is None:
                lines.append(f"| {a} | {b} | {len(sets[a])} | | {why} | |")
                continue
            lines.append(f"| {a} | {b} | {len(sets[a])} | {r['diff']:+.3f} [{r['lo']:+.3f}, {r['hi']:+.3f}] | {_p(r['p'])} | "
                         f"{_p(r['item']['p'])} |")
        lines.append("")
    elif not sets:
        lines += ["## Paired comparisons", "", "Not compared: no row has per-grasp test results (test_items.csv) of every trial.", ""]
    return lines + charts(rows)
