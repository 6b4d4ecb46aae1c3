#!/usr/bin/env bash
# View planning with three converged TOG-v2 seeds (issue 19 item 5: >= 3 seeds of the TOG model).
# The models: TOG-v2 with the affordance loss at the default lambda, partial views, held-out
# instances, seeds 0, 1, 2, each stopped on a plateau of validation instance mAP
# (sweeps/tog_viewplan_models.yaml size=cpu, the coupling study's `v2_aff-partial-instance` row; the
# coupling study's own run directory serves as well). For each seed: choose Affordance-VP's
# percentile on the TUNING scenes pooled over the seeds (tune.sh), then evaluate every family on the
# EVALUATION scenes (evaluate.sh, 8 instances per pair: 128 scenes per seed); combine.py seeds
# pools them into studies/tog_viewplan/seeds/.
# Usage, from the repository root: studies/tog_viewplan/seeds.sh SWEEP_RUNS_DIR RUNS_ROOT
#   SWEEP_RUNS_DIR: sweeps/runs/tog_viewplan_models_cpu (or the coupling study's sweeps/runs/tog_coupling_cpu)
set -euo pipefail
export OMP_NUM_THREADS=1
RUNS=$1; ROOT=$2
mapfile -t CKS < <(python studies/tog_viewplan/combine.py ckpts "$RUNS" model._target_=zoo.tog.TOGv2 \
  model.affordance.weight=0.5 data.views=partial data.split=instance)
if [ "${#CKS[@]}" -lt 3 ]; then
  echo "seeds.sh: ${#CKS[@]} complete v2_aff-partial-instance trials under $RUNS; need 3" >&2; exit 1
fi
for i in "${!CKS[@]}"; do
  bash studies/tog_viewplan/tune.sh "${CKS[$i]}" "$ROOT/seed$i"
done
PCT=$(python studies/tog_viewplan/combine.py tune "$ROOT"/seed*/tune-p*/2* | tee /dev/stderr | awk '/^best percentile/ {print $3}')
for i in "${!CKS[@]}"; do
  PERCENTILE=$PCT INSTANCES=8 bash studies/tog_viewplan/evaluate.sh "${CKS[$i]}" "$ROOT/seed$i"
done
printf '%s\n' "${CKS[@]}" > "$ROOT/checkpoints.txt"
python studies/tog_viewplan/combine.py seeds studies/tog_viewplan/seeds "$ROOT"/seed*
