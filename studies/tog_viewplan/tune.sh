#!/usr/bin/env bash
# Choose Affordance-VP's affordance percentile on the TUNING scenes (scenes.split=tune: instances
# 200-201, disjoint from the evaluation instances 100-104), every family, one extra view.
# Usage: studies/tog_viewplan/tune.sh CKPT RUNS_ROOT
set -euo pipefail
CK=$1; ROOT=$2
PAIRS='scenes.pairs=[pan-pour,watering_can-dispense,brush-brush,cup-drink]'
for P in 80 90 95; do
  python -m zoo plan ckpt="$CK" scenes.split=tune scenes.family=all "$PAIRS" scenes.instances=2 \
    pipeline.extra_views=1 planner.percentile=$P runs_root="$ROOT" name=tune-p$P progress=false images=0
done
