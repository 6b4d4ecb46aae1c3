#!/bin/bash
# Publish a finished planar seed study (the ablation, sigma_q or K) into studies/DEST/:
#   bash studies/gaussian_ablation/publish.sh SPEC DEST [sim] [breakdown]
# e.g. bash studies/gaussian_ablation/publish.sh sweeps/gaussian_ablation_seeds.yaml gaussian_ablation sim breakdown
#      bash studies/gaussian_ablation/publish.sh sweeps/gaussian_sigma_seeds.yaml gaussian_sigma
# Run from the repository root after `zoo sweep SPEC size=cpu --workers 2` completed; the study is
# read from its journal next to SPEC (SPEC_DIR/STUDY.journal) and its runs from SPEC_DIR/runs/STUDY.
#  1. the report (zoo sweep report SPEC size=cpu), into SPEC_DIR/reports/STUDY/;
#  sim: 2. every trial's tested checkpoint (the best by validation) in the PyBullet false-positive
#          check (zoo simulate mode=false_positives, 30 single-object scenes each; the checkpoints
#          split over SIM_JOBS=2 processes), into the report's sim/ folder, and 3. the report again, now with the simulated success beside each row;
#  breakdown: 4. why each row misses on the validation split (breakdown.py, every row);
#  (SIM_ARGS: more zoo simulate overrides, e.g. false_positives.scenes=10)
#  5. report.md, trials.csv, the PNG figures, sim/false_positives.csv and breakdown.csv into studies/DEST/.
set -euo pipefail
spec=$1; dest=studies/$2; shift 2
sim=no; breakdown=no
for a in "$@"; do
  case $a in sim) sim=yes ;; breakdown) breakdown=yes ;; *) echo "unknown step $a (sim, breakdown)" >&2; exit 2 ;; esac
done
py=${PYTHON:-python}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} PYTHONPATH=${PYTHONPATH:-$PWD}
root=$(dirname "$spec")
study=$($py -c "import sys; from zoo.sweep import load_spec; print(load_spec(sys.argv[1], size='cpu').study)" "$spec")
journal=$root/$study.journal
report=$root/reports/$study
test -f "$journal" || { echo "publish.sh: no journal $journal (run the study first)" >&2; exit 1; }
$py -m zoo sweep report "$spec" size=cpu --storage "$journal"
if [ $sim = yes ]; then
  # the tested checkpoints split over SIM_JOBS processes (one core each), their CSVs joined into sim/
  jobs=${SIM_JOBS:-2}
  rm -rf "$report"/sim "$report"/sim_part*
  for i in $(seq 0 $((jobs - 1))); do
    args=$($py - "$root/runs/$study" "$i" "$jobs" <<'PY'
import sys
from pathlib import Path
from zoo.cli.simulate import _tested_checkpoint
runs, i, n = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
ckpts = [_tested_checkpoint(m) for m in sorted(runs.glob("*/test_metrics.json"))][i::n]
if ckpts:     # labelled by run folder, as with false_positives.runs_dir
    print(f"false_positives.ckpts=[{','.join(ckpts)}] false_positives.labels=[{','.join(Path(c).parent.parent.name for c in ckpts)}]")
PY
)
    if [ -n "$args" ]; then
      # shellcheck disable=SC2086
      $py -m zoo simulate mode=false_positives $args ${SIM_ARGS:-} run_dir="$report/sim_part$i" > "$report/sim_part$i.log" 2>&1 &
    fi
  done
  wait
  mkdir -p "$report"/sim
  $py - "$report" <<'PY'
import csv, sys
from pathlib import Path
report = Path(sys.argv[1])
rows, fields = [], None
for part in sorted(report.glob("sim_part*/false_positives.csv")):
    with open(part, newline="") as f:
        r = csv.DictReader(f)
        fields = fields or r.fieldnames
        rows += list(r)
if not rows:
    sys.exit(f"publish.sh: no simulation results under {report}/sim_part*/ (see {report}/sim_part*.log)")
with open(report / "sim" / "false_positives.csv", "w", newline="") as f:
    w = csv.DictWriter(f, fields)
    w.writeheader()
    w.writerows(sorted(rows, key=lambda r: r["run_dir"]))
print(f"publish.sh: {len(rows)} checkpoints simulated")
PY
  $py -m zoo sweep report "$spec" size=cpu --storage "$journal"
fi
mkdir -p "$dest"
if [ $breakdown = yes ]; then
  $py studies/gaussian_ablation/breakdown.py "$spec" "$journal" "$dest/breakdown.csv"
fi
cp "$report"/report.md "$report"/trials.csv "$dest"/
cp "$report"/*.png "$dest"/
if [ $sim = yes ]; then cp "$report"/sim/false_positives.csv "$dest"/; fi
echo "publish.sh: $study published in $dest"
