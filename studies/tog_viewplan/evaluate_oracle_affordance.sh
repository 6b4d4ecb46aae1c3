#!/usr/bin/env bash
# The same evaluation with Affordance-VP following the ground-truth (oracle) affordance field
# instead of TOG-v2's head (grasps still scored by TOG-v2): whether a better affordance changes
# the planner's views and outcomes. Usage: studies/tog_viewplan/evaluate_oracle_affordance.sh CKPT RUNS_ROOT
set -euo pipefail
CK=$1; ROOT=$2
PAIRS='scenes.pairs=[pan-pour,watering_can-dispense,brush-brush,cup-drink]'
python -m zoo plan report ckpt="$CK" scenes.split=eval scenes.family=all "$PAIRS" scenes.instances=5 \
  pipeline.extra_views=2 pipeline.affordance=oracle 'pipeline.planners=[none,uncertainty,affordance_vp]' \
  planner.percentile=80 runs_root="$ROOT" name=eval-oracle-affordance progress=false images=0
