"""Merge the per-family `zoo plan report` runs of this study into one set of tables.

    python studies/tog_viewplan/combine.py tune RUN_DIR ...           # Affordance-VP success@1 of each tuning run
    python studies/tog_viewplan/combine.py report OUT_DIR RUN_DIR ...  # tables.md, plan_table.csv, plan_sign_tests.csv

Every RUN_DIR holds the `plan_results.json` of one run; the merged results are summarised with
`zoo.tog.plan_pipeline.summarise` (per scene family, object-task pair, planner and number of extra
views), exactly as `zoo plan report` summarises one run.
"""
from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

from zoo.tog.plan_pipeline import family_markdown, summarise, summary_rows


def load(run_dirs: list[str]) -> tuple[list[dict], int]:
    results = []
    for d in run_dirs:
        path = Path(d) / "plan_results.json"
        if not path.is_file():
            sys.exit(f"combine.py: {path}: not found (expected a zoo plan run directory)")
        results += json.loads(path.read_text())
    extra = max(len(s) for r in results for s in r["planners"].values()) - 1
    return results, extra


def tune(run_dirs: list[str]) -> None:
    for d in run_dirs:
        results, extra = load([d])
        cfg = (Path(d) / "plan_config.yaml").read_text()
        pct = next((ln.split(":", 1)[1].strip() for ln in cfg.splitlines() if ln.strip().startswith("percentile:")), "?")
        s = summarise(results, extra)
        row = s["pairs"]["overall"]
        print(f"{d}: percentile={pct} scenes={s['scenes']} affordance_vp@0={row['affordance_vp@0']:.3f} affordance_vp@1={row['affordance_vp@1']:.3f}")


def report(out: str, run_dirs: list[str]) -> None:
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


if __name__ == "__main__":
    if len(sys.argv) < 3 or sys.argv[1] not in ("tune", "report"):
        sys.exit(__doc__)
    if sys.argv[1] == "tune":
        tune(sys.argv[2:])
    else:
        report(sys.argv[2], sys.argv[3:])
