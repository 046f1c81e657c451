#!/usr/bin/env bash
# The ablation of issue 24, one factor at a time from experiments/sdd_ped_to_biker_real_ablation.yaml, each in its
# own output folder. Resumable: run it again and every benchmark carries on where it stopped.
#
#   bash experiments/ablation.sh            # PEFT_MOTION overrides the command, OUT the output root
#
# The order puts the references first (the shipped settings of full FT, MoSA and encoder tuning, and MoSA without and
# FT with the smoothed selection: the first learning curves put the validation optimum before epoch 9), then one factor
# each for full FT and MoSA, then the rest of the learning-rate / rank / selection grid. After each factor, its kept
# models are re-read on validation with fresh draws (--revalidate: validation_table.md in its folder), where a setting
# is chosen; its table.md is the test windows' reading. `python experiments/compare_factor.py $OUT/<factor> $OUT/base`
# pairs each run of a factor with the same run of the reference (experiments/README.md reads the factors that way).
set -euo pipefail
PEFT_MOTION=${PEFT_MOTION:-peft-motion}
CONFIG=experiments/sdd_ped_to_biker_real_ablation.yaml
OUT=${OUT:-runs/sdd_ped_to_biker_real_ablation}

factor() {
    local name=$1
    shift
    echo "== ${name} ($*) start $(date -Is)"
    /usr/bin/time -f "== ${name} wall %e s" $PEFT_MOTION benchmark "$CONFIG" --output-dir "$OUT/$name" "$@"
    $PEFT_MOTION benchmark "$CONFIG" --output-dir "$OUT/$name" "$@" --revalidate > /dev/null
}

factor base --methods full mosa encoder mosa_raw full_smoothed
factor random_draw --methods full mosa mosa_raw --set data.n_target_rule=random
# from here on MoSA is the shipped one (raw selection: mosa_raw), chosen on the re-read of the factors above
factor val_rounds5 --methods full mosa_raw --set evaluation.val_rounds=5
factor augment --methods full mosa mosa_raw --set adapt.augment=true
# target homogeneity: the cyclists of one location, the 5 gates videos (119 windows: 30 validation, 59 test, 30 pool)
factor one_location --methods full mosa mosa_raw --set "data.target={labels: [Biker], scenes: [gates]}" \
    --set data.target_val=30 --set data.target_test=59
# the base was continued on 192-px crops: at 256 px it is 2.3x worse on its own domain before any adaptation
# (experiments/README.md, which reads only this factor's rows without training: its adapted runs would mix the crop
# with the base's own geometry shift)
factor crop256 --methods full mosa_raw --set data.crop_size=256
factor fp32 --methods full mosa_raw --set precision=fp32
factor base
