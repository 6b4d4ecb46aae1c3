#!/usr/bin/env bash
# The whole study, from the repository root: train the small TOG-v2 (3 minutes), choose the planner
# percentile on the tuning scenes, evaluate every family on the evaluation scenes, merge the tables.
# Writes scratch runs under checkpoints/tog_viewplan/ and the tables into studies/tog_viewplan/.
set -euo pipefail
export OMP_NUM_THREADS=1
ROOT=checkpoints/tog_viewplan
python -m zoo fit model=tog_v2 model.graph=none data=synthetic_tog data.views=partial trainer.max_epochs=30 \
  +trainer.max_time=00:00:03:00 runs_root=$ROOT name=tog_v2_vp
CK=$(ls -t $ROOT/tog_v2_vp/*/checkpoints/best-epoch*.ckpt | head -1)
bash studies/tog_viewplan/tune.sh "$CK" $ROOT
python studies/tog_viewplan/combine.py tune $ROOT/tune-p*/2*
bash studies/tog_viewplan/evaluate.sh "$CK" $ROOT
python studies/tog_viewplan/combine.py report studies/tog_viewplan $ROOT/eval-*/2*
