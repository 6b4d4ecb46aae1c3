"""Statistics of sweep studies.

Group comparisons for "repeat" studies (:func:`compare_groups`): one-way ANOVA when every group
looks normal, else Kruskal–Wallis. Normality is checked per group with the Shapiro–Wilk test
(scipy.stats.shapiro, alpha 0.05); it needs at least 3 values per group, so a group of fewer counts
as "not shown normal" and the rank-based Kruskal–Wallis H test (scipy.stats.kruskal) is used.
Otherwise the one-way ANOVA F test (scipy.stats.f_oneway) is used.

Seeds and paired tests on the same test images (``zoo sweep report`` of studies whose trials
test their best checkpoint):

- :func:`mean_interval`: mean, standard deviation and the 95% Student-t interval of the mean over
  seeds (one value per seed).
- :func:`paired_bootstrap`: the comparison of two configurations on the same images. The unit is
  the test image: each image's correctness is averaged over the seeds of each configuration, and
  the difference of the two seed-mean accuracies is resampled over images (paired: an image is
  drawn with both its values). The interval is the percentile interval of the resampled
  differences; the two-sided p is that of the shifted bootstrap null (the resampled differences
  minus the observed one, whose absolute value reaches the observed difference's). Seeds are
  pooled by averaging, so an image that every seed gets right counts once, not once per seed.
- :func:`mcnemar_exact`: McNemar's exact test on two 0/1 vectors of the same items (the
  two-sided binomial test of the discordant pairs at 1/2), with :func:`mcnemar_seed_matched`
  pooling seed-matched pairs (seed s of one configuration against seed s of the other) as a
  cross-check. Pooled pairs of one image are not independent, so its p is optimistic when seeds
  agree; the bootstrap's p is the one a report's verdicts use.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from zoo.errors import ConfigError

__all__ = ["compare_groups", "normality", "mean_interval", "mcnemar_exact", "mcnemar_seed_matched", "paired_bootstrap",
           "two_level_bootstrap", "seed_weights", "seed_multisets", "shifted_p", "holm"]


def normality(values: Sequence[float], alpha: float = 0.05) -> tuple[bool, float | None]:
    """``(passes, p)`` of Shapiro–Wilk; groups of fewer than 3 values (or all equal) do not pass."""
    from scipy import stats

    vals = [float(v) for v in values]
    if len(vals) < 3 or max(vals) == min(vals):
        return False, None
    p = float(stats.shapiro(vals).pvalue)
    return p > alpha, p


def compare_groups(groups: Mapping[str, Sequence[float]], alpha: float = 0.05) -> dict:
    """Compare >= 2 groups of metric values.

    Returns ``{"test": "anova"|"kruskal", "statistic": F or H, "p": p, "normal": bool,
    "shapiro": {group: p or None}, "n": {group: size}, "mean": {group: mean}}``.
    """
    from scipy import stats

    groups = {str(k): [float(v) for v in vals] for k, vals in groups.items()}
    if len(groups) < 2:
        raise ConfigError("groups", f"need at least 2 groups to compare, got {len(groups)}")
    for k, vals in groups.items():
        if not vals:
            raise ConfigError(f"groups.{k}", "is empty")
    checks = {k: normality(v, alpha) for k, v in groups.items()}
    normal = all(ok for ok, _ in checks.values())
    samples = list(groups.values())
    if normal:
        res = stats.f_oneway(*samples)
        test = "anova"
    else:
        try:
            res = stats.kruskal(*samples)
        except ValueError:          # every value identical: no ranks to compare
            return {"test": "kruskal", "statistic": math.nan, "p": math.nan, "normal": False,
                    "shapiro": {k: p for k, (_, p) in checks.items()}, "n": {k: len(v) for k, v in groups.items()},
                    "mean": {k: sum(v) / len(v) for k, v in groups.items()}}
        test = "kruskal"
    return {"test": test, "statistic": float(res.statistic), "p": float(res.pvalue), "normal": normal,
            "shapiro": {k: p for k, (_, p) in checks.items()}, "n": {k: len(v) for k, v in groups.items()},
            "mean": {k: sum(v) / len(v) for k, v in groups.items()}}


def mean_interval(values: Sequence[float], level: float = 0.95) -> dict:
    """``{"n", "mean", "sd", "lo", "hi"}`` of ``values`` (e.g. one test accuracy per seed).

    ``sd`` is the sample standard deviation (ddof 1); ``[lo, hi]`` the Student-t interval of the
    mean at ``level`` (``mean ± t(level, n-1) · sd / sqrt(n)``). With one value ``sd``, ``lo`` and
    ``hi`` are NaN: one seed says nothing about the spread.
    """
    import numpy as np
    from scipy import stats

    x = np.asarray([float(v) for v in values], float)
    if x.size == 0:
        raise ConfigError("values", "is empty: no value to average")
    if not 0 < level < 1:
        raise ConfigError("level", f"must be in (0, 1), got {level}")
    mean = float(x.mean())
    if x.size < 2:
        return {"n": 1, "mean": mean, "sd": math.nan, "lo": math.nan, "hi": math.nan}
    sd = float(x.std(ddof=1))
    half = float(stats.t.ppf(0.5 + level / 2, x.size - 1)) * sd / math.sqrt(x.size)
    return {"n": int(x.size), "mean": mean, "sd": sd, "lo": mean - half, "hi": mean + half}


def _binary(a, name: str):
    import numpy as np

    x = np.asarray(a)
    if x.size and not np.isin(x, (0, 1)).all():
        raise ConfigError(name, "expected 0/1 (or boolean) correctness values")
    return x.astype(bool)


def mcnemar_exact(a, b) -> dict:
    """McNemar's exact test of two 0/1 vectors over the same items (``a[i]``, ``b[i]``: item ``i``).

    Returns ``{"n", "a_only", "b_only", "p"}``: the items only ``a`` got right, only ``b`` got right,
    and the two-sided exact p (``scipy.stats.binomtest(a_only, a_only + b_only, 0.5)``; 1 when no
    item is discordant).
    """
    import numpy as np
    from scipy import stats

    x, y = _binary(a, "a"), _binary(b, "b")
    if x.shape != y.shape or x.ndim != 1:
        raise ConfigError("b", f"expected a vector of the same items as a ({x.shape}), got shape {y.shape}")
    a_only, b_only = int(np.sum(x & ~y)), int(np.sum(~x & y))
    p = 1.0 if a_only + b_only == 0 else float(stats.binomtest(a_only, a_only + b_only, 0.5).pvalue)
    return {"n": int(x.size), "a_only": a_only, "b_only": b_only, "p": min(1.0, p)}


def mcnemar_seed_matched(a: Mapping[int, Sequence], b: Mapping[int, Sequence]) -> dict:
    """:func:`mcnemar_exact` on the pairs of every seed both have (``{seed: per-item 0/1}`` each),
    pooled: item ``i`` of seed ``s`` of ``a`` against item ``i`` of seed ``s`` of ``b``. Adds
    ``"seeds"`` (the seeds used)."""
    import numpy as np

    seeds = sorted(set(a) & set(b))
    if not seeds:
        raise ConfigError("seeds", f"no seed in common ({sorted(a)} against {sorted(b)})")
    res = mcnemar_exact(np.concatenate([np.asarray(a[s]) for s in seeds]), np.concatenate([np.asarray(b[s]) for s in seeds]))
    return {**res, "seeds": seeds}


def paired_bootstrap(a, b, n_boot: int = 10000, level: float = 0.95, seed: int = 0) -> dict:
    """Paired bootstrap over items of the difference of two seed-mean accuracies.

    ``a`` and ``b`` are 0/1 arrays of shape ``(seeds, items)`` (or ``(items,)``: one seed), item
    ``i`` the same image in both; their seed counts may differ. With ``d_i = mean_s a[s, i] -
    mean_s b[s, i]``, returns ``{"n", "diff", "lo", "hi", "p", "n_boot"}``: ``diff = mean_i d_i``
    (= accuracy of a minus accuracy of b, seed-averaged), the percentile interval at ``level`` of
    ``n_boot`` resamples of the items (``numpy.random.default_rng(seed)``), and the two-sided p
    ``(1 + #{|d* - diff| >= |diff|}) / (1 + n_boot)`` (the shifted null; 1 when ``diff`` is 0).
    """
    import numpy as np

    x = np.atleast_2d(_binary(a, "a")).astype(float)
    y = np.atleast_2d(_binary(b, "b")).astype(float)
    if x.shape[1] != y.shape[1]:
        raise ConfigError("b", f"has {y.shape[1]} items, a has {x.shape[1]}: compare on the same images")
    if x.shape[1] == 0:
        raise ConfigError("a", "has no items")
    if int(n_boot) < 100:
        raise ConfigError("n_boot", f"must be >= 100 resamples, got {n_boot}")
    d = x.mean(0) - y.mean(0)
    diff = float(d.mean())
    rng = np.random.default_rng(seed)
    n = d.size
    boots = np.empty(int(n_boot))
    chunk = max(1, 2_000_000 // n)
    for start in range(0, int(n_boot), chunk):
        stop = min(int(n_boot), start + chunk)
        boots[start:stop] = d[rng.integers(0, n, size=(stop - start, n))].mean(1)
    alpha = (1 - level) / 2
    lo, hi = (float(v) for v in np.quantile(boots, [alpha, 1 - alpha]))
    # 1e-12: the same float sum in another order must count as reaching |diff|
    extreme = int(np.sum(np.abs(boots - diff) >= abs(diff) - 1e-12)) if diff != 0 else int(n_boot)
    p = min(1.0, (1 + extreme) / (1 + int(n_boot)))
    return {"n": int(n), "diff": diff, "lo": lo, "hi": hi, "p": p, "n_boot": int(n_boot)}


def seed_multisets(k: int) -> int:
    """How many distinct multisets of ``k`` seeds a resample of ``k`` seeds with replacement can
    draw: ``C(2k − 1, k)`` (10 for 3 seeds, 126 for 5)."""
    return math.comb(2 * int(k) - 1, int(k))


def seed_weights(rng, n_boot: int, seeds_a: Sequence, seeds_b: Sequence) -> tuple:
    """The seed level of a two-level bootstrap: ``(Wa, Wb, paired)``, ``Wa`` ``(n_boot, len(seeds_a))``
    the share of each of ``a``'s seeds in each resample (counts of a draw of ``len(seeds_a)`` seeds with
    replacement, over their number). When both rows have the same seeds the rows are paired by seed:
    one draw of seed labels serves both (``paired`` True); otherwise each row's seeds are drawn apart."""
    import numpy as np

    sa, sb = [int(s) for s in seeds_a], [int(s) for s in seeds_b]
    if not sa or not sb:
        raise ConfigError("seeds", "a row has no seed to resample")
    paired = sorted(sa) == sorted(sb) and len(set(sa)) == len(sa)

    def weights(idx, k):
        w = np.zeros((idx.shape[0], k))
        np.add.at(w, (np.arange(idx.shape[0])[:, None], idx), 1.0)
        return w / idx.shape[1]

    ia = rng.integers(0, len(sa), size=(int(n_boot), len(sa)))
    if paired:              # the same seed labels in both rows: seed sa[j] is at position pos_b[j] of b
        pos_b = np.array([sb.index(s) for s in sa])
        return weights(ia, len(sa)), weights(pos_b[ia], len(sb)), True
    ib = rng.integers(0, len(sb), size=(int(n_boot), len(sb)))
    return weights(ia, len(sa)), weights(ib, len(sb)), False


def shifted_p(boots, diff: float, null: float = 0.0) -> float:
    """The two-sided p of the shifted bootstrap null ``a − b = null``:
    ``(1 + #{|d* − diff| ≥ |diff − null|}) / (1 + R)`` over the ``R`` finite resamples (1 when
    ``diff`` equals ``null``)."""
    import numpy as np

    d = np.asarray(boots, float)
    d = d[np.isfinite(d)]
    gap = abs(diff - null)
    # 1e-12: the same float sum in another order must count as reaching the gap
    extreme = int(np.sum(np.abs(d - diff) >= gap - 1e-12)) if gap > 1e-15 else int(d.size)
    return min(1.0, (1 + extreme) / (1 + int(d.size)))


def two_level_bootstrap(a, b, seeds_a: Sequence | None = None, seeds_b: Sequence | None = None, n_boot: int = 10000,
                        level: float = 0.95, seed: int = 0, null: float = 0.0) -> dict:
    """Two-level paired bootstrap of the difference of two rows' mean accuracies: seeds, then items.

    ``a`` ``(seeds, items)`` and ``b`` ``(seeds', items)``: per trained network (one row each) its
    per-item values (0/1 correctness, or any per-item score), item ``i`` the same test item in both.
    Each resample first draws each row's seeds with replacement (paired by seed when both rows have
    the same ``seeds_a`` / ``seeds_b`` labels: one draw serves both, :func:`seed_weights`), then draws
    the items with replacement (one draw for both rows), and takes the difference of the two rows'
    means over the drawn networks and items. So the interval covers both what retraining and what
    another test set would change, where :func:`paired_bootstrap` holds the trained networks fixed.
    ``numpy.random.default_rng(seed)`` draws the seed level, then the items, chunk by chunk.

    Returns ``{"n", "k_a", "k_b", "paired", "multisets", "diff", "lo", "hi", "p", "n_boot", "null",
    "seed_diffs"}``: ``diff`` the observed difference of the means, ``[lo, hi]`` the percentile interval
    at ``level``, ``p`` the two-sided p of :func:`shifted_p` against ``a − b = null``, ``multisets``
    the number of distinct seed draws the seed level can make (:func:`seed_multisets` of each row;
    their product when unpaired), ``seed_diffs`` the seed-matched differences ``{seed: mean a[s] −
    mean b[s]}`` of paired rows (``{}`` otherwise).
    """
    import numpy as np

    x = np.atleast_2d(np.asarray(a, float))
    y = np.atleast_2d(np.asarray(b, float))
    if x.ndim != 2 or y.ndim != 2 or x.shape[1] != y.shape[1]:
        raise ConfigError("b", f"has shape {y.shape}, a {x.shape}: compare the same items")
    if x.shape[1] == 0:
        raise ConfigError("a", "has no items")
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise ConfigError("a", "holds a value that is not finite")
    if int(n_boot) < 100:
        raise ConfigError("n_boot", f"must be >= 100 resamples, got {n_boot}")
    seeds_a = list(range(x.shape[0])) if seeds_a is None else list(seeds_a)
    seeds_b = list(range(y.shape[0])) if seeds_b is None else list(seeds_b)
    if len(seeds_a) != x.shape[0] or len(seeds_b) != y.shape[0]:
        raise ConfigError("seeds", f"{len(seeds_a)} / {len(seeds_b)} seed labels for {x.shape[0]} / {y.shape[0]} rows of values")
    rng = np.random.default_rng(seed)
    n, R = x.shape[1], int(n_boot)
    wa, wb, paired = seed_weights(rng, R, seeds_a, seeds_b)
    boots = np.empty(R)
    chunk = max(1, 2_000_000 // (n * (x.shape[0] + y.shape[0])))
    for start in range(0, R, chunk):
        stop = min(R, start + chunk)
        idx = rng.integers(0, n, size=(stop - start, n))
        ma, mb = x[:, idx].mean(-1).T, y[:, idx].mean(-1).T          # (resamples, seeds): each network on the drawn items
        boots[start:stop] = (wa[start:stop] * ma).sum(1) - (wb[start:stop] * mb).sum(1)
    diff = float(x.mean() - y.mean())
    alpha = (1 - level) / 2
    lo, hi = (float(v) for v in np.quantile(boots, [alpha, 1 - alpha]))
    multisets = seed_multisets(len(seeds_a)) if paired else seed_multisets(len(seeds_a)) * seed_multisets(len(seeds_b))
    seed_diffs = {int(s): float(x[i].mean() - y[seeds_b.index(s)].mean()) for i, s in enumerate(seeds_a)} if paired else {}
    return {"n": int(n), "k_a": len(seeds_a), "k_b": len(seeds_b), "paired": paired, "multisets": multisets, "diff": diff,
            "lo": lo, "hi": hi, "p": shifted_p(boots, diff, null), "n_boot": R, "null": float(null), "seed_diffs": seed_diffs}


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjustment of a family of p-values, in their order.

    With the ``m`` finite p's sorted, ``p(1) ≤ … ≤ p(m)``, the adjusted ``p(i)`` is
    ``max_{j ≤ i} min(1, (m − j + 1) p(j))``; rejecting where the adjusted p is below alpha keeps
    the chance of any false rejection in the family at most alpha. NaN stays NaN and does not count
    in ``m``.
    """
    ps = [float(p) for p in pvalues]
    finite = sorted((p, i) for i, p in enumerate(ps) if math.isfinite(p))
    m = len(finite)
    out = [math.nan] * len(ps)
    running = 0.0
    for j, (p, i) in enumerate(finite):
        running = max(running, min(1.0, (m - j) * p))
        out[i] = running
    return out
