#!/bin/bash
# Publish a finished planar seed study (the ablation, sigma_q or K) into studies/DEST/:
#   bash studies/gaussian_ablation/publish.sh SPEC DEST [sim] [breakdown]
# e.g. bash studies/gaussian_ablation/publish.sh sweeps/gaussian_ablation_seeds.yaml gaussian_ablation sim breakdown
#      bash studies/gaussian_ablation/publish.sh sweeps/gaussian_sigma_seeds.yaml gaussian_sigma
# Run from the repository root after `zoo sweep SPEC size=cpu --workers 2` completed; the study is
# read from its journal next to SPEC (SPEC_DIR/STUDY.journal) and its runs from SPEC_DIR/runs/STUDY.
#  1. the report (zoo sweep report SPEC size=cpu), into SPEC_DIR/reports/STUDY/;
#  sim: 2. every trial's tested checkpoint (the best by validation) in the PyBullet false-positive
#          check (zoo simulate mode=false_positives, 30 single-object scenes each; SIM_JOBS=2
#          processes), into each run's false_positives/ folder (kept: a rerun simulates only the
#          runs without one), joined into the report's sim/false_positives.csv, and 3. the
#          report again, now with the simulated success beside each row;
#          (SIM_ARGS: more zoo simulate overrides, e.g. false_positives.scenes=10)
#  breakdown: 4. why each row misses on the validation split (breakdown.py, every row; kept in
#          each run's miss_breakdown.json);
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
  # each run's tested checkpoint, simulated into RUN/false_positives/ unless done before (a rerun
  # simulates only the runs finished since), over SIM_JOBS processes of one core; then joined
  jobs=${SIM_JOBS:-2}
  todo=$($py - "$root/runs/$study" <<'PY'
import sys
from pathlib import Path
from zoo.runs import tested_checkpoint
for m in sorted(Path(sys.argv[1]).glob("*/test_metrics.json")):
    if not (m.parent / "false_positives" / "false_positives.csv").is_file():
        print(m.parent, tested_checkpoint(m))
PY
)
  pids=()
  for i in $(seq 0 $((jobs - 1))); do
    echo "$todo" | awk -v i=$i -v n=$jobs 'NF == 2 && (NR - 1) % n == i' | while read -r run ckpt; do
      # labelled by run folder, as with false_positives.runs_dir
      $py -m zoo simulate mode=false_positives "false_positives.ckpts=[$ckpt]" "false_positives.labels=[$(basename "$run")]" \
          ${SIM_ARGS:-} run_dir="$run/false_positives" > "$run/false_positives.log" 2>&1 \
        || { echo "publish.sh: simulation of $ckpt failed, see $run/false_positives.log" >&2; exit 1; }
    done &
    pids+=($!)
  done
  for p in "${pids[@]}"; do wait "$p"; done      # set -e: a failed simulation stops here
  mkdir -p "$report"/sim
  $py - "$root/runs/$study" "$report/sim/false_positives.csv" <<'PY'
import csv, sys
from pathlib import Path
rows, fields = [], None
for part in sorted(Path(sys.argv[1]).glob("*/false_positives/false_positives.csv")):
    with open(part, newline="") as f:
        r = csv.DictReader(f)
        fields = fields or r.fieldnames
        rows += list(r)
if not rows:
    sys.exit(f"publish.sh: no simulation results under {sys.argv[1]}/*/false_positives/")
with open(sys.argv[2], "w", newline="") as f:
    w = csv.DictWriter(f, fields)
    w.writeheader()
    w.writerows(rows)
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
