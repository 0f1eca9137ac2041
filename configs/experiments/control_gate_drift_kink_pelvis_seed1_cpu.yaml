# Model issue, how far one training run is from another: the shipped recipe
# (control_gate_drift_kink_pelvis_cpu.yaml = configs/default/control_dual.yaml) with seed 1, the
# one change (the ControlNet's initial weights, the batches, the noise and the augmentations are
# drawn anew; `--seed 2 --out ...` gives the next). About 55 min on one core; resume with the same command.
extends: control_gate_drift_kink_pelvis_cpu.yaml
out: ${HOME}/ikmo-runs/control_gate_drift_kink_pelvis_seed1_cpu
seed: 1
