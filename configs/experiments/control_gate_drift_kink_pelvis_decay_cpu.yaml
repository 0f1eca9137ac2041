# Model issue, the learning-rate schedule: the shipped recipe (control_gate_drift_kink_pelvis_cpu.yaml)
# stops at step 3 452 of a 20 000-step cosine, where the rate is still 94 % of its peak. Here the
# cosine ends at 3 452 (decayed to lr_final_ratio 0.1 × lr), the one change. About 55 min on one
# core; run it with --budget and resume with the same command.
extends: control_gate_drift_kink_pelvis_cpu.yaml
out: ${HOME}/ikmo-runs/control_gate_drift_kink_pelvis_decay_cpu
steps: 3452
stop_at: 0
