"""The report's tables from ``results.json``: ``python studies/good_knn/tables.py [RESULTS]``.

One table per set, feature and study: the mean and standard deviation of the instance accuracy
over the partitions for each value, and the test ``zoo.stats.compare_groups`` chose (Shapiro-Wilk
on every group: one-way ANOVA if all pass at 0.05, else Kruskal-Wallis).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

NAMES = {"small": "small set (1200 views, cv10)", "large": "large set (1500 views, holdout3x80)",
         "good": "GOOD", "ggcnn": "GG-CNN encoder", "k": "K (150 bins)", "bins": "bins (K = 3)"}


def test_line(res: dict) -> str:
    name = "one-way ANOVA F" if res["test"] == "anova" else "Kruskal-Wallis H"
    line = f"{name} = {res['statistic']:.3g}, p = {res['p']:.2g}"
    failed = [g for g, p in res["shapiro"].items() if p is not None and p < 0.05]
    return line + (" (all groups normal)" if not failed else
                   f" (Shapiro-Wilk p < 0.05 for {', '.join(failed)})")


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else argv
    path = Path(args[0]) if args else Path(__file__).with_name("results.json")
    results = json.loads(path.read_text())
    for key in sorted(results, key=lambda k: (k.split("/")[0] != "small", k.split("/")[1] != "good", k.split("/")[2] != "k")):
        res = results[key]
        s, f, st = key.split("/")
        groups = list(res["mean"])
        print(f"### {NAMES[s]}, {NAMES[f]}, {NAMES[st]}: {test_line(res)}\n")
        print("| " + ("K" if st == "k" else "bins") + " | " + " | ".join(groups) + " |")
        print("|---|" + "---:|" * len(groups))
        print("| mean | " + " | ".join(f"{res['mean'][g]:.3f}" for g in groups) + " |")
        print("| sd | " + " | ".join(f"{res['std'][g]:.3f}" for g in groups) + " |\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
