#!/usr/bin/env bash
# The evaluation: every scene family on the EVALUATION scenes (scenes.split=eval: instances from
# 100 on, $INSTANCES per pair, default 5), GCNGrasp-VP's four object-task pairs, every planner, 1 and
# 2 extra views, Affordance-VP with the percentile chosen by tune.sh ($PERCENTILE, default 80, the
# choice of the one-seed run). One `zoo plan report` run per family.
# Usage: studies/tog_viewplan/evaluate.sh CKPT RUNS_ROOT
set -euo pipefail
CK=$1; ROOT=$2
PAIRS='scenes.pairs=[pan-pour,watering_can-dispense,brush-brush,cup-drink]'
for F in default grazing two_regions self_occlusion; do
  python -m zoo plan report ckpt="$CK" scenes.split=eval scenes.family=$F "$PAIRS" scenes.instances=${INSTANCES:-5} \
    pipeline.extra_views=2 planner.percentile=${PERCENTILE:-80} runs_root="$ROOT" name=eval-$F progress=false images=2
done
