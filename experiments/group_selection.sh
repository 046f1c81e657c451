#!/usr/bin/env bash
# Issue 29 on the synthetic world: the agent shift (experiments/synthetic_group_selection.yaml, which also pretrains
# the Y-Net-Mod base on the plaza pedestrians), the scene shift (the same base, pedestrians in the unseen junction
# layout) and the street shift (the same base, pedestrians walking in the lanes of the `street` scene of the
# `shared_street` world, whose plaza files are the demo world's). Resumable: run it again and each benchmark carries
# on where it stopped.
#
#   bash experiments/group_selection.sh       # PEFT_MOTION overrides the command, OUT the output root
set -euo pipefail
PEFT_MOTION=${PEFT_MOTION:-peft-motion}
CONFIG=experiments/synthetic_group_selection.yaml
OUT=${OUT:-runs/synthetic_group_selection}

echo "== agent shift start $(date -Is)"
/usr/bin/time -f "== agent shift wall %e s" $PEFT_MOTION benchmark "$CONFIG" --output-dir "$OUT/agent"
echo "== scene shift start $(date -Is)"
/usr/bin/time -f "== scene shift wall %e s" $PEFT_MOTION benchmark "$CONFIG" --output-dir "$OUT/scene" \
    --set "data.target={labels: [Pedestrian], scenes: [junction]}" \
    --set "pretrain.checkpoint=$OUT/agent/pretrained/model"
echo "== street shift start $(date -Is)"
/usr/bin/time -f "== street shift wall %e s" $PEFT_MOTION benchmark "$CONFIG" --output-dir "$OUT/street" \
    --set data.root=runs/shared_street_world --set data.synthetic_world=shared_street \
    --set "data.target={labels: [Pedestrian], scenes: [street]}" \
    --set "pretrain.checkpoint=$OUT/agent/pretrained/model"
