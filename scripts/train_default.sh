#!/usr/bin/env bash
# Reproduces the shipped default model from scratch on a CPU machine (or a GPU, if present):
# data → base → three ControlNets → one checkpoint folder with two variants → evaluation.
# About 5 hours on 2 CPU cores (base 1.7 h, then the three ControlNets one after another, each about 1 h,
# 3 452 steps at batch 16). Re-running resumes every stage from its last checkpoint.
#
# The data includes Bandai-Namco-Research-Motiondataset-2 (CC BY-NC 4.0), so the weights are
# non-commercial. For commercial terms, train on the permissive open corpus alone:
#   CORPUS=open bash scripts/train_default.sh
set -euo pipefail
cd "$(dirname "$0")/.."
export IKMO_CACHE="${IKMO_CACHE:-$HOME/.cache/ikmo}"
CORPUS="${CORPUS:-open+bandai2}"
OUT="${OUT:-python/ikmo/assets/default}"
DATA="$IKMO_CACHE/data/$CORPUS"

if [ "$CORPUS" = "open" ]; then ikmo data prepare --corpus open; else ikmo data prepare; fi
ikmo train base --config configs/default/base.yaml --data "$DATA"
for name in dual single norot; do
  ikmo train control --config "configs/default/control_$name.yaml" --data "$DATA"
done
# The ControlNets stop at their configs' stop_at, part-way along a longer cosine schedule, so their
# weights are in last/ (a resumable state), not final/.
ikmo train assemble runs/default/control_dual/last -o "$OUT" \
  --variant single=runs/default/control_single/last --variant no-rotation=runs/default/control_norot/last
ikmo eval --model "$OUT" --data "$DATA" --rotations
