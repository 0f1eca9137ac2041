#!/usr/bin/env bash
# The GPU recipe: train the Motion ControlNet on the lent device from a pack, within its limits.
#
#   ikmo data pack "$IKMO_CACHE/data/open+bandai2" -o .gpu/pack.safetensors   # here, once (30 MiB)
#   bash scripts/train_gpu.sh --dry-run          # here: checks the limits, a few CPU steps, torch only
#   bash scripts/train_gpu.sh --minutes 8        # on the device (carry .gpu); weights land in $OUT/weights
#
# Options: python -m ikmo.train.gpu --help. The device has torch but no Rust toolchain, so the run
# takes the torch-only path; --dry-run forces that path here too.
set -euo pipefail
cd "$(dirname "$0")/.."
export PYTHONPATH="$PWD/python${PYTHONPATH:+:$PYTHONPATH}" PYTHONUNBUFFERED=1
for arg in "$@"; do
  if [ "$arg" = "--dry-run" ]; then export IKMO_NO_RUST=1; fi
done
exec python3 -m ikmo.train.gpu "$@"
