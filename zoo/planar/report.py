"""The planar report plug-in of ``zoo sweep report``: rectangle accuracy over seeds, tested on the same images.

Registered by name in :data:`zoo.registry.REPORTS` and loaded by :mod:`zoo.sweep.plugins` (this
module imports nothing of zoo.sweep; :func:`section` gets zoo.sweep's generic helpers as ``kit``).
It reports the studies whose trials tested planar checkpoints (:func:`recognises`), and, as the
fallback, studies with no tested trial yet.

For a ``repeat`` study (rows: the sampler's configurations, labelled by their ``name``) or a
``grid`` study (rows: grid points, seeds pooled) whose trials tested their best checkpoint
(spec ``test: true``: each trial's ``test`` metrics and ``test_items.csv``), the report gets:

- **Test accuracy**: per row, over its seeds, mean ± standard deviation and the 95% Student-t
  interval of the test accuracy at IoU 0.25/0.30/0.35/0.40/0.45 (angle 30°) and at angle 15°
  (IoU 0.25), in percent (:func:`zoo.stats.mean_interval`), with how many seeds converged
  (:class:`zoo.callbacks.Plateau`).
- **Claims** (the spec's ``claims``, metrics read by :func:`test_column`) and **paired comparisons**
  of every two rows at IoU 0.25: the difference of the seed-mean accuracies with its 95% interval
  and p from the two-level paired bootstrap (:func:`zoo.stats.two_level_bootstrap`: the seeds,
  paired by seed, then the test images; the interval covers retraining), the seed-matched
  differences, and, as the test of *these trained networks*, the bootstrap over images alone
  (:func:`zoo.stats.paired_bootstrap`) and McNemar's exact p on seed-matched pairs
  (:func:`zoo.stats.mcnemar_seed_matched`). The claims are one family: their two-level p's are
  adjusted by Holm's step-down method (:func:`zoo.stats.holm`) and a verdict uses the adjusted p
  (:func:`claim_verdicts`); the paired comparisons of every two rows are exploratory and not
  adjusted. The report says what the number of seeds allows (:func:`seed_note`).
- the sections of the plug-ins that extend this one (``kit.supplements``: the simulated grasp
  success of :mod:`zoo.sim.report`);
- ``## Curves``: the learning curves (zoo.sweep's) and ``accuracy_vs_iou.png``: test accuracy
  against the IoU threshold per row, at 30° and 15°, with 95% t-interval error bars.

Paired comparisons need every trial's ``test_items.csv`` to list the same image ids in the same
order; otherwise the report says so and compares nothing.
"""
from __future__ import annotations

import csv
import math
import re
from pathlib import Path

import numpy as np

from zoo.charts import curves
from zoo.stats import holm, mcnemar_seed_matched, mean_interval, paired_bootstrap, seed_multisets, two_level_bootstrap

__all__ = ["THREAD", "FALLBACK", "CLAIM_EXAMPLES", "recognises", "claim_metric", "section", "test_column", "read_items",
           "claim_verdicts", "seed_note", "IOUS", "TEST_COLUMNS", "ALPHA", "N_BOOT", "CLAIM_HEADER"]

THREAD = "planar"
FALLBACK = True         # also reports a study none of whose trials tested anything yet
CLAIM_EXAMPLES = ("iou_0.25", "iou_0.45", "angle_15", "acc_iou25_ang15", "drop_0.25_0.45")

IOUS = (0.25, 0.30, 0.35, 0.40, 0.45)
#: (header, test_items column) of the test-accuracy table
TEST_COLUMNS = tuple((f"IoU {iou:.2f}", f"acc_iou{round(iou * 100)}") for iou in IOUS) + (("IoU 0.25, 15°", "acc_iou25_ang15"),)
ALPHA = 0.05            # a claim's verdict: Holm-adjusted two-level bootstrap p below this
N_BOOT = 10000          # bootstrap resamples (numpy default_rng(0))
TEST_ITEMS = "test_items.csv"


def test_column(metric: str) -> str | None:
    """A claim's metric -> the column of ``test_items.csv`` (``None`` if it names none).

    ``iou_0.25`` .. (IoU threshold, angle 30°) -> ``acc_iou25``; ``angle_15`` (IoU 0.25) ->
    ``acc_iou25_ang15``; ``iou_0.30_angle_15`` -> ``acc_iou30_ang15``; a column name is itself.
    ``drop_0.25_0.45`` (how a row degrades as the IoU threshold tightens) -> ``drop:acc_iou25:acc_iou45``:
    per image, right at IoU 0.25 but wrong at 0.45 (lower is better; a claim on it says that ``a``
    drops less than ``b``)."""
    m = re.fullmatch(r"drop_(0?\.\d+)_(0?\.\d+)", metric)
    if m:
        lo, hi = (test_column(f"iou_{g}") for g in m.groups())
        return f"drop:{lo}:{hi}" if lo and hi and float(m.group(1)) < float(m.group(2)) else None
    m = re.fullmatch(r"acc_iou(\d{2})(?:_ang(\d{1,2}))?", metric)
    if m:
        return metric
    m = re.fullmatch(r"(?:iou_(0?\.\d+))?(?:_?angle_(\d{1,2}))?", metric)
    if not m or not (m.group(1) or m.group(2)):
        return None
    iou = round(float(m.group(1)) * 100) if m.group(1) else 25
    deg = int(m.group(2)) if m.group(2) else 30
    if not 0 < iou < 100 or not 0 < deg <= 90:
        return None
    return f"acc_iou{iou}" + ("" if deg == 30 else f"_ang{deg}")


def claim_metric(metric: str) -> bool:
    """Whether a spec's claim may name ``metric`` (a rectangle-accuracy metric, :func:`test_column`)."""
    return test_column(metric) is not None


def _items_path(t) -> Path | None:
    path = t.user_attrs.get("test_items")
    candidates = [Path(path)] if path else []
    if t.user_attrs.get("run_dir"):
        candidates.append(Path(t.user_attrs["run_dir"]) / TEST_ITEMS)
    return next((p for p in candidates if p.is_file()), None)


def recognises(t) -> bool:
    """Whether a trial tested a planar checkpoint: rectangle accuracies (``test/acc_*``) among its
    test metrics, or ``acc_*`` columns in its ``test_items.csv``."""
    if any(str(k).startswith("test/acc_") for k in (t.user_attrs.get("test") or {})):
        return True
    path = _items_path(t)
    if path is None:
        return False
    with open(path, newline="") as f:
        header = next(csv.reader(f), [])
    return any(c.startswith("acc_") for c in header)


def read_items(t) -> dict | None:
    """A trial's ``test_items.csv`` as ``{"ids": [...], column: 0/1 array}`` (``None`` when it has none)."""
    path = _items_path(t)
    if path is None:
        return None
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    cols = [c for c in (rows[0] if rows else {}) if c.startswith("acc_")]
    out: dict = {"ids": [r["id"] for r in rows]}
    for c in cols:
        out[c] = np.array([int(r[c]) for r in rows], dtype=np.int8)
    return out


def _test_value(t, items: dict | None, column: str) -> float | None:
    test = t.user_attrs.get("test") or {}
    if f"test/{column}" in test:
        return float(test[f"test/{column}"])
    if items is not None and column in items and len(items[column]):
        return float(items[column].mean())
    return None


def _pct(v: float) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{100 * v:.1f}"


def _cell(st: dict) -> str:
    if st["n"] < 2:
        return _pct(st["mean"])
    return f"{_pct(st['mean'])} ± {_pct(st['sd'])} [{_pct(st['lo'])}, {_pct(st['hi'])}]"


def _p(p: float) -> str:
    return f"{p:.2g}" if p < 0.001 else f"{p:.3f}"


def _column(items: dict, column: str):
    """A per-image 0/1 column of a trial's items: ``acc_...`` as read, or ``drop:LOW:HIGH`` (right at
    the looser threshold, wrong at the tighter: ``LOW − HIGH``); ``None`` when a column is absent."""
    if column.startswith("drop:"):
        _, lo, hi = column.split(":")
        return items[lo] - items[hi] if lo in items and hi in items else None
    return items.get(column)


def _compare(rows_items: dict, a: str, b: str, column: str, null: float = 0.0) -> dict | None:
    """Rows ``a`` and ``b`` on ``column``: the two-level bootstrap (seeds, then images; its p against
    ``a − b = null``), under ``"item"`` the bootstrap over images of these trained networks, and the
    seed-matched McNemar test; ``None`` without items."""
    ia, ib = rows_items.get(a) or {}, rows_items.get(b) or {}
    ca = {s: _column(it, column) for s, it in ia.items()}
    cb = {s: _column(it, column) for s, it in ib.items()}
    if not ca or not cb or any(v is None for v in (*ca.values(), *cb.values())):
        return None
    A = np.stack([ca[s] for s in sorted(ca)])
    B = np.stack([cb[s] for s in sorted(cb)])
    two = two_level_bootstrap(A, B, sorted(ca), sorted(cb), n_boot=N_BOOT, seed=0, null=null)
    res = {"acc_a": float(A.mean()), "acc_b": float(B.mean()), **two, "item": paired_bootstrap(A, B, n_boot=N_BOOT, seed=0)}
    try:
        mc = mcnemar_seed_matched(ca, cb)
        res.update(mcnemar_p=mc["p"], a_only=mc["a_only"], b_only=mc["b_only"], seeds=mc["seeds"])
    except Exception:                   # no seed in common: the bootstrap (seed means) still compares them
        res.update(mcnemar_p=math.nan, a_only=None, b_only=None, seeds=[])
    return res


def _mcnemar_cell(r: dict) -> str:
    if not r["seeds"]:
        return "n/a (no common seed)"
    return f"{_p(r['mcnemar_p'])} ({r['a_only']}/{r['b_only']})"


#: the header of a planar claims table (``studies/*/headline.py`` reads it back by these names)
CLAIM_HEADER = ("claim", "a", "b", "metric", "a (%)", "b (%)", "a − b [95% CI]", "seed-matched a − b", "p (seeds and images)",
                "Holm p", "95% CI (these networks)", "p (these networks)", "McNemar p", "verdict")


def seed_note(ks) -> str:
    """What the rows' numbers of seeds (``ks``) allow a claim to say: how many distinct seed draws the
    seed level of the two-level bootstrap has, and what a verdict of it means."""
    ks = sorted({int(k) for k in ks})
    if not ks:
        return ""
    k = ks[0]
    if k < 2:
        return ("A row with one seed has no seed spread to resample: its retraining variance is unknown, so the "
                "two-level interval is as narrow as the images' alone and says nothing about retraining.")
    counts = ", ".join(f"{seed_multisets(n)} for {n}" for n in ks)
    return (f"With {k} seeds a row's seed level has only {seed_multisets(k)} distinct draws (multisets of {k} seeds"
            + (f"; {counts}" if len(ks) > 1 else "") + "); paired rows share one draw. So the two-level interval is built "
            f"from {seed_multisets(k)} seed configurations, and the bootstrap's seed variance is the plug-in one, "
            f"{k - 1}/{k} of the sample variance: with so few seeds the interval is, if anything, too narrow. A claim "
            f"supported here holds across these {k} retrainings and over test images like these; it does not bound "
            f"what another seed would give. A claim not shown is not shown equal: {k} seeds cannot tell the rows "
            "apart at this spread. More seeds (the spec's `sampler.seeds`; a resumed study runs only the missing "
            "trials) sharpen the seed level.")


def _method(n_items: int, ks) -> list[str]:
    return [f"Paired on the same {n_items} test images. `a − b`: difference of the seed-mean accuracies (points). "
            f"**Two-level paired bootstrap** (the verdict's test; {N_BOOT} resamples, numpy seed 0): each resample draws "
            "each row's seeds with replacement (one draw for both rows where their seeds match: paired by seed), then "
            "the test images with replacement (one draw for both rows), and takes the difference of the means over the "
            "drawn networks and images; the 95% percentile interval and the two-sided p of the shifted null cover "
            "retraining as well as the test set. `seed-matched a − b`: the difference per seed. **Holm p**: the "
            "two-level p's of the spec's claims adjusted as one family by Holm's step-down method; a verdict is "
            f"`supported` / `contradicted` when its Holm p is below {ALPHA}, else `not shown`. **These networks**: the "
            f"paired bootstrap over images alone ({N_BOOT} resamples, seed 0; each image's correctness averaged over a "
            "row's seeds), which holds the trained networks fixed; McNemar: exact p on the seed-matched pairs pooled "
            "(a only / b only right), which counts an image once per seed. Neither decides a verdict.", "",
            seed_note(ks)]


def _claim_metric(c: dict) -> str:
    return c["metric"] + ("" if c.get("margin") is None else f" (margin {c['margin']:g})")


def _diff_ci(r: dict) -> str:
    return f"{100 * r['diff']:+.1f} [{100 * r['lo']:+.1f}, {100 * r['hi']:+.1f}]"


def _seed_diffs(r: dict) -> str:
    if not r.get("seed_diffs"):
        return "n/a (seeds differ)"
    return ", ".join(f"{100 * v:+.1f}" for _, v in sorted(r["seed_diffs"].items()))


def _claim_result(items: dict, c: dict) -> dict | None:
    """A claim's comparison; its p is against ``a − b = −margin`` (``+margin`` for a drop, lower is better)."""
    col = test_column(c["metric"])
    margin = c.get("margin") or 0.0
    return _compare(items, c["a"], c["b"], col, null=margin if str(col).startswith("drop:") else -margin)


def claim_verdicts(claims: list[dict], results: list[dict | None], verdict, alpha: float = ALPHA) -> list[str]:
    """The verdict of each claim from its comparison (``None``: not compared), by ``verdict``
    (``kit.claim_verdict``: result, margin, alpha -> words); the two-level p's of the compared claims
    are adjusted together (:func:`zoo.stats.holm`, stored as ``p_holm`` in each result) and a verdict
    uses the adjusted p. A ``drop_X_Y`` claim (lower is better) is judged on ``b − a``."""
    adjusted = iter(holm([r["p"] for r in results if r is not None]))
    out = []
    for c, r in zip(claims, results):
        if r is None:
            out.append("not compared: a row has no tested trial")
            continue
        r["p_holm"] = next(adjusted)
        if str(test_column(c["metric"])).startswith("drop:"):      # lower is better: the verdict of b − a
            flipped = {**r, "diff": -r["diff"], "lo": -r["hi"], "hi": -r["lo"], "null": -r["null"]}
            out.append(verdict(flipped, c.get("margin"), alpha).replace("(a > b)", "(a drops less)")
                       .replace("(b > a)", "(b drops less)").replace("a − b", "b − a"))
        else:
            out.append(verdict(r, c.get("margin"), alpha))
    return out


def section(spec, rows, out_dir: Path, kit) -> list[str]:
    """The report's planar seed-study sections (see the module docstring); ``[]`` when no trial was
    tested and the spec does not test."""
    out_dir = Path(out_dir)
    seed_of, converged = kit.seed_of, kit.converged
    tested = [(k, ts) for k, ts in rows if any(t.user_attrs.get("test") or read_items(t) for t in ts)]
    if not tested and not spec.test:
        return []
    lines = ["## Test accuracy over seeds", ""]
    if not tested:
        return lines + ["No completed trial has test results yet.", ""]
    items = {k: {} for k, _ in rows}
    for k, ts in rows:
        for t in ts:
            it = read_items(t)
            if it is not None:
                items[k][seed_of(t)] = it
    lines += [f"Test accuracy (%) of each trial's best checkpoint (chosen by `{spec.metric}` on validation), over "
              "seeds: mean ± sd [95% t interval of the mean]; `converged`: trials whose validation metric reached "
              "the plateau rule (`callbacks=study`) before max_epochs.", "",
              "| configuration | seeds | converged | " + " | ".join(h for h, _ in TEST_COLUMNS) + " |",
              "|---|---:|---:|" + "---:|" * len(TEST_COLUMNS)]
    for k, ts in rows:
        cells = []
        for _, col in TEST_COLUMNS:
            vals = [v for v in (_test_value(t, items[k].get(seed_of(t)), col) for t in ts) if v is not None]
            st = mean_interval(vals) if vals else None
            cells.append(_cell(st) if st else "n/a")
        lines.append(f"| {k} | {len(ts)} | {converged(ts)} | " + " | ".join(cells) + " |")
    lines.append("")
    unconverged = [t for _, ts in rows for t in ts if t.user_attrs.get("converged") is False]
    if unconverged:
        lines += ["Not converged (stopped at max_epochs): " + ", ".join(
            f"trial {t.number} ({k}, seed {seed_of(t)})" for k, ts in rows for t in ts if t in unconverged) + ".", ""]

    # the same images everywhere?
    id_lists = {tuple(it["ids"]) for per in items.values() for it in per.values()}
    same = len(id_lists) == 1
    n_items = len(next(iter(id_lists))) if same else 0
    if not same:
        lines += ["## Paired comparisons", "",
                  "Not compared: the trials' test_items.csv list different test images "
                  f"({len(id_lists)} different id lists; pin data.test_seed so every seed is tested on the same scenes)."
                  if id_lists else "Not compared: no trial wrote test_items.csv.", ""]
    else:
        ks = sorted({len(per) for per in items.values() if per})
        lines_method = _method(n_items, ks)
        if spec.claims:
            lines += ["## Claims", "", *lines_method, "", "| " + " | ".join(CLAIM_HEADER) + " |",
                      "|---|---|---|---|" + "---:|" * 9 + "---|"]
            results = [_claim_result(items, c) for c in spec.claims]
            for c, r, verdict in zip(spec.claims, results, claim_verdicts(spec.claims, results, kit.claim_verdict)):
                if r is None:
                    lines.append(f"| {c['name']} | {c['a']} | {c['b']} | {c['metric']} | | | | | | | | | | {verdict} |")
                    continue
                it = r["item"]
                lines.append(f"| {c['name']} | {c['a']} | {c['b']} | {_claim_metric(c)} | {_pct(r['acc_a'])} | {_pct(r['acc_b'])} | "
                             f"{_diff_ci(r)} | {_seed_diffs(r)} | {_p(r['p'])} | {_p(r['p_holm'])} | "
                             f"[{100 * it['lo']:+.1f}, {100 * it['hi']:+.1f}] | {_p(it['p'])} | {_mcnemar_cell(r)} | {verdict} |")
            lines.append("")
            if any(str(test_column(c["metric"])).startswith("drop:") for c in spec.claims):
                lines += ["`drop_X_Y`: the share of test images whose top-1 grasp is right at IoU X but wrong at IoU Y "
                          "(%, lower is better); such a claim says that a drops less than b.", ""]
        names = [k for k, _ in rows if items.get(k)]
        if len(names) >= 2:
            lines += ["## Paired comparisons at IoU 0.25", "",
                      ("As for the claims; these comparisons of every two rows are exploratory: no multiplicity "
                       "adjustment, no verdict." if spec.claims else " ".join(lines_method) + " No multiplicity adjustment."), "",
                      "| a | b | a − b [95% CI] | p (seeds and images) | p (these networks) | McNemar p |",
                      "|---|---|---:|---:|---:|---:|"]
            for i, a in enumerate(names):
                for b in names[i + 1:]:
                    r = _compare(items, a, b, "acc_iou25")
                    if r is not None:
                        lines.append(f"| {a} | {b} | {_diff_ci(r)} | {_p(r['p'])} | {_p(r['item']['p'])} | {_mcnemar_cell(r)} |")
            lines.append("")

    lines += kit.supplements(rows)
    return lines + kit.curves(rows, _accuracy_vs_iou(spec, rows, out_dir))


def _accuracy_vs_iou(spec, rows, out_dir: Path) -> list[tuple[str, str]]:
    """``accuracy_vs_iou.png`` (test accuracy against the IoU threshold per row, at 30° and 15°, 95% t
    intervals) drawn into ``out_dir``: ``[(png, note)]``, ``[]`` when no row has every point."""
    panels: dict[str, dict] = {}
    for angle, suffix in ((30, ""), (15, "_ang15")):
        panel = {}
        for k, ts in rows:
            pts = []
            for iou in IOUS:
                col = f"acc_iou{round(iou * 100)}{suffix}"
                vals = [v for v in (_test_value(t, None, col) for t in ts) if v is not None]
                if not vals:
                    vals = [float(it[col].mean()) for it in (read_items(t) for t in ts) if it and col in it]
                pts.append(mean_interval(vals) if vals else None)
            if all(p is not None for p in pts):
                panel[k] = (list(IOUS), [p["mean"] for p in pts], [p["lo"] for p in pts], [p["hi"] for p in pts])
        if panel:
            panels[f"angle {angle}°"] = panel
    if not panels:
        return []
    curves(out_dir / "accuracy_vs_iou.png", f"{spec.study}: test accuracy vs IoU threshold (mean, 95% t interval)",
           "IoU threshold", "test accuracy", panels, xticks=IOUS, dodge=0.003, ylim=(-0.02, 1.02))
    return [("accuracy_vs_iou.png", "Accuracy vs IoU: error bars are 95% t intervals over seeds, cut at 0 and 1.")]
