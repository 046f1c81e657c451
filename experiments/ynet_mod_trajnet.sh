#!/usr/bin/env bash
# Issue 29: a Y-Net-Mod base for the real SDD cyclists, trained as the zoo's Y-Net base was: the SDD TrajNet
# pedestrians at 128-px crops (experiments/sdd_trajnet.yaml, 2.5 epochs), then continued at 192-px crops
# (experiments/sdd_trajnet_192.yaml, 0.3 epochs), with model.type ynet_mod. Each stage is resumable: run the script
# again after an interruption and it carries on where it stopped (a finished stage is reused as it is).
# The model it trained ships as model_zoo/ynet_mod_sdd_trajnet_192 (its card has the numbers and wall times).
#
#   bash experiments/ynet_mod_trajnet.sh      # PEFT_MOTION overrides the command, OUT the output root
set -euo pipefail
PEFT_MOTION=${PEFT_MOTION:-peft-motion}
OUT=${OUT:-runs}

echo "== ynet_mod 128 px start $(date -Is)"
/usr/bin/time -f "== ynet_mod 128 px wall %e s" $PEFT_MOTION pretrain experiments/sdd_trajnet.yaml \
    --set model.type=ynet_mod --set name=sdd_trajnet_ynet_mod --output-dir "$OUT/sdd_trajnet_ynet_mod"
echo "== ynet_mod 192 px start $(date -Is)"
/usr/bin/time -f "== ynet_mod 192 px wall %e s" $PEFT_MOTION pretrain experiments/sdd_trajnet_192.yaml \
    --set model.type=ynet_mod --set name=sdd_trajnet_ynet_mod_192 \
    --set "pretrain.init_from=$OUT/sdd_trajnet_ynet_mod/pretrained/model" --output-dir "$OUT/sdd_trajnet_ynet_mod_192"
echo "== ynet_mod test $(date -Is)"
$PEFT_MOTION evaluate experiments/sdd_trajnet_192.yaml --set model.type=ynet_mod \
    --checkpoint "$OUT/sdd_trajnet_ynet_mod_192/pretrained/model" --split source_test
