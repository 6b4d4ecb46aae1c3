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

__all__ = ["compare_groups", "normality", "mean_interval", "mcnemar_exact", "mcnemar_seed_matched", "paired_bootstrap"]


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
