"""Group comparisons for "repeat" studies: one-way ANOVA when every group looks normal, else Kruskal–Wallis.

Normality is checked per group with the Shapiro–Wilk test (scipy.stats.shapiro, alpha 0.05); it
needs at least 3 values per group, so a group of fewer counts as "not shown normal" and the
rank-based Kruskal–Wallis H test (scipy.stats.kruskal) is used. Otherwise the one-way ANOVA F
test (scipy.stats.f_oneway) is used.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from zoo.errors import ConfigError

__all__ = ["compare_groups", "normality"]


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
