# Model issue, the keyframe-kink term's weight: the shipped recipe (control_gate_drift_kink_pelvis_cpu.yaml,
# root-relative term at weight 50) with the term at 150, the one change. About 55 min on one core;
# run it with --budget and resume with the same command.
extends: control_gate_drift_kink_pelvis_cpu.yaml
out: ${HOME}/ikmo-runs/control_gate_drift_kink150_pelvis_cpu
keyframe_kink_loss: 150.0
