#!/usr/bin/env bash
# Issue 29 on the synthetic world: the agent shift (experiments/synthetic_group_selection.yaml, which also pretrains
# the Y-Net-Mod base on the plaza pedestrians) and the scene shift (the same base, pedestrians in the unseen junction
# layout). Resumable: run it again and each benchmark carries on where it stopped.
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
