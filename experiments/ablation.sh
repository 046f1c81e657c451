#!/usr/bin/env bash
# The ablation of issue 24, one factor at a time from experiments/sdd_ped_to_biker_real_ablation.yaml, each in its
# own output folder. Resumable: run it again and every benchmark carries on where it stopped.
#
#   bash experiments/ablation.sh            # PEFT_MOTION overrides the command, OUT the output root
#
# The order puts the references first (the shipped settings of full FT, MoSA and encoder tuning, and MoSA without and
# FT with the smoothed selection: the first learning curves put the validation optimum before epoch 9), then one factor
# each for full FT and MoSA, then the rest of the learning-rate / rank / selection grid.
set -euo pipefail
PEFT_MOTION=${PEFT_MOTION:-peft-motion}
CONFIG=experiments/sdd_ped_to_biker_real_ablation.yaml
OUT=${OUT:-runs/sdd_ped_to_biker_real_ablation}

factor() {
    local name=$1
    shift
    echo "== ${name} ($*) start $(date -Is)"
    /usr/bin/time -f "== ${name} wall %e s" $PEFT_MOTION benchmark "$CONFIG" --output-dir "$OUT/$name" "$@"
}

factor base --methods full mosa encoder mosa_raw full_smoothed
factor random_draw --methods full mosa --set data.n_target_rule=random
factor val_rounds5 --methods full mosa --set evaluation.val_rounds=5
factor augment --methods full mosa --set adapt.augment=true
factor crop256 --methods full mosa --set data.crop_size=256
factor fp32 --methods full mosa --set precision=fp32
factor base
