"""Merge the per-family `zoo plan report` runs of this study into one set of tables.

    python studies/tog_viewplan/combine.py tune RUN_DIR ...           # Affordance-VP success@1 per percentile
    python studies/tog_viewplan/combine.py report OUT_DIR RUN_DIR ...  # tables.md, plan_table.csv, plan_sign_tests.csv
    python studies/tog_viewplan/combine.py seeds OUT_DIR SEED_DIR ...  # the same pooled over model seeds + seeds.md
    python studies/tog_viewplan/combine.py ckpts SWEEP_RUNS KEY=VALUE ...  # best checkpoints of matching trials, by seed

Every RUN_DIR holds the `plan_results.json` of one run; the merged results are summarised with
`zoo.tog.plan_pipeline.summarise` (per scene family, object-task pair, planner and number of extra
views), exactly as `zoo plan report` summarises one run. `tune` pools the runs of each
`planner.percentile` (one per model seed, say) and prints the best percentile last.

`seeds`: each SEED_DIR holds the evaluation runs (`eval-*/*/plan_results.json`) of one TOG-v2 seed
on the same scenes. The pooled tables count a (scene, seed) as one paired outcome (the sign tests
then pool the seeds); `seeds.md` gives each planner's success per seed and its mean ± sd over the
seeds, per scene family and object-task pair, so that a difference can be read against the spread
between models.
"""
from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

from zoo.stats import mean_interval
from zoo.tog.plan_pipeline import family_markdown, paired_outcomes, summarise, summary_rows


def load(run_dirs: list[str]) -> tuple[list[dict], int]:
    results = []
    for d in run_dirs:
        path = Path(d) / "plan_results.json"
        if not path.is_file():
            sys.exit(f"combine.py: {path}: not found (expected a zoo plan run directory)")
        results += json.loads(path.read_text())
    extra = max(len(s) for r in results for s in r["planners"].values()) - 1
    return results, extra


def _percentile(run_dir: str) -> str:
    cfg = (Path(run_dir) / "plan_config.yaml").read_text()
    return next((ln.split(":", 1)[1].strip() for ln in cfg.splitlines() if ln.strip().startswith("percentile:")), "?")


def tune(run_dirs: list[str]) -> None:
    by_pct: dict[str, list[str]] = {}
    for d in run_dirs:
        by_pct.setdefault(_percentile(d), []).append(d)
    best = None
    for pct, dirs in sorted(by_pct.items(), key=lambda kv: float(kv[0]) if kv[0] != "?" else -1):
        results, extra = load(dirs)
        row = summarise(results, extra)["pairs"]["overall"]
        print(f"percentile={pct} runs={len(dirs)} scenes={len(results)} "
              f"affordance_vp@0={row['affordance_vp@0']:.3f} affordance_vp@1={row['affordance_vp@1']:.3f}")
        if best is None or row["affordance_vp@1"] > best[1]:   # ties keep the lower percentile
            best = (pct, row["affordance_vp@1"])
    print(f"best percentile {best[0]}")


def report(out: str, run_dirs: list[str], results: list[dict] | None = None, extra: int | None = None) -> dict:
    if results is None:
        results, extra = load(run_dirs)
    s = summarise(results, extra)
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "tables.md").write_text("\n".join(family_markdown(s)).lstrip("\n") + "\n")
    for name, rows in zip(("plan_table.csv", "plan_sign_tests.csv"), summary_rows(s)):
        with open(out_dir / name, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            for r in rows:
                w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else ("" if v is None else v)) for k, v in r.items()})
    print(f"{len(results)} scenes -> {out_dir}/tables.md, plan_table.csv, plan_sign_tests.csv")
    return s


def _mean_sd(vals: list[float]) -> str:
    if not vals:
        return ""
    st = mean_interval(vals)
    return f"{st['mean']:.2f} ± {st['sd'] if st['n'] > 1 else 0.0:.2f}"


def seeds(out: str, seed_dirs: list[str]) -> None:
    per_seed, pooled = [], []
    for d in seed_dirs:
        runs = sorted(str(p.parent) for p in Path(d).glob("eval-*/*/plan_results.json"))
        if not runs:
            sys.exit(f"combine.py: {d}: no eval-*/*/plan_results.json (expected one seed's evaluation runs)")
        results, extra = load(runs)
        per_seed.append((d, summarise(results, extra)))
        pooled += results
        ids = sorted(r["scene"]["id"] for r in results)
        if per_seed[1:] and ids != per_seed[0][2]:
            sys.exit(f"combine.py: {d}: its scenes differ from those of {per_seed[0][0]} (the seeds must share the scenes)")
        per_seed[-1] += (ids,)
    extra = max(s["extra_views"] for _, s, _ in per_seed)
    s = report(out, [], pooled, extra)
    cols = [c for c in next(iter(s["pairs"].values())) if c != "n" and (c == "none@0" or not c.endswith("@0"))]
    lines = [f"# View planning over {len(per_seed)} TOG-v2 seeds", "",
             "Success of the executed grasp, mean ± sd over the model seeds (each seed on the same scenes); "
             "`planner@k`: after k extra views.", ""]
    lines += [f"Seed runs: " + ", ".join(f"`{d}`" for d, *_ in per_seed), ""]
    for fam, fs in s["families"].items():
        lines += [f"## Scene family `{fam}` ({fs['scenes'] // len(per_seed)} scenes per seed)", "",
                  "| object-task | " + " | ".join(cols) + " |", "|---|" + "---:|" * len(cols)]
        for pair in fs["pairs"]:
            cells = []
            for c in cols:
                vals = [ss["families"][fam]["pairs"][pair][c] for _, ss, _ in per_seed
                        if fam in ss["families"] and pair in ss["families"][fam]["pairs"]]
                cells.append(_mean_sd([v for v in vals if v is not None]))
            lines.append(f"| {'**overall**' if pair == 'overall' else pair} | " + " | ".join(cells) + " |")
        lines.append("")
    # every family together, per object-task pair: success over seeds and Affordance-VP's sign tests
    lines += ["## Every family together, per object-task pair", "",
              "| object-task | " + " | ".join(cols) + " |", "|---|" + "---:|" * len(cols)]
    for pair in s["pairs"]:
        cells = [_mean_sd([v for v in (ss["pairs"].get(pair, {}).get(c) for _, ss, _ in per_seed) if v is not None]) for c in cols]
        lines.append(f"| {'**overall**' if pair == 'overall' else pair} | " + " | ".join(cells) + " |")
    others = [p for p in s["planners"] if p not in ("none", "affordance_vp")]
    tests = [(p, k) for p in ["none", *others] for k in range(1, extra + 1)]
    lines += ["", "Sign tests of Affordance-VP against each planner over every (scene, seed) of the pair "
              "(scenes only one of the two solves: Affordance-VP's / the other's, two-sided p):", "",
              "| object-task | " + " | ".join(f"vs {p}@{k}" for p, k in tests) + " |", "|---|" + "---:|" * len(tests)]
    for pair in s["pairs"]:
        rows = [r for r in pooled if pair == "overall" or f"{r['scene']['class']}-{r['scene']['task']}" == pair]
        cells = []
        for p, k in tests:
            t = paired_outcomes(rows, "affordance_vp", p, k)
            cells.append(f"{t['only_affordance_vp']}/{t['only_' + p]} p={t['sign_test_p']:.3f}")
        lines.append(f"| {'**overall**' if pair == 'overall' else pair} | " + " | ".join(cells) + " |")
    lines.append("")
    lines += ["## Every family, per seed", "", "| seed run | scenes | " + " | ".join(cols) + " |", "|---|---:|" + "---:|" * len(cols)]
    for d, ss, _ in per_seed:
        row = ss["pairs"]["overall"]
        lines.append(f"| `{d}` | {ss['scenes']} | " + " | ".join("" if row[c] is None else f"{row[c]:.2f}" for c in cols) + " |")
    (Path(out) / "seeds.md").write_text("\n".join(lines) + "\n")
    print(f"{len(per_seed)} seeds -> {out}/seeds.md")


def ckpts(runs: str, filters: list[str]) -> None:
    """Print the best checkpoint of every complete trial under ``runs`` (a sweep's run directory)
    whose resolved ``config.yaml`` matches each ``dotted.key=value``, one per line, by seed."""
    from omegaconf import OmegaConf

    found = []
    for cfg_path in sorted(Path(runs).glob("trial-*/config.yaml")):
        cfg = OmegaConf.load(cfg_path)
        if all(str(OmegaConf.select(cfg, k)) == v for k, v in (f.split("=", 1) for f in filters)):
            best = sorted(cfg_path.parent.glob("checkpoints/best-epoch*.ckpt"))
            if best and (cfg_path.parent / "test_items.csv").is_file():   # tested: the trial is complete
                found.append((int(cfg.seed), str(best[-1])))
    for _, path in sorted(found):
        print(path)


if __name__ == "__main__":
    if len(sys.argv) < 3 or sys.argv[1] not in ("tune", "report", "seeds", "ckpts"):
        sys.exit(__doc__)
    if sys.argv[1] == "ckpts":
        ckpts(sys.argv[2], sys.argv[3:])
    elif sys.argv[1] == "tune":
        tune(sys.argv[2:])
    elif sys.argv[1] == "seeds":
        seeds(sys.argv[2], sys.argv[3:])
    else:
        report(sys.argv[2], sys.argv[3:])
