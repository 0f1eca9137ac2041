# Model issue: control_gate_drift_kink_pelvis_decay_cpu.yaml (the cosine ending at the last step)
# trained on bandai2 alone, for the held-out line; control_gate_drift_kink_bandai2_cpu.yaml is the
# same with the rate near its peak at the stop. About 45 min on one core; resume with the same command.
extends: control_gate_drift_kink_pelvis_decay_cpu.yaml
data: ${IKMO_CACHE}/data/bandai2
out: ${HOME}/ikmo-runs/control_gate_drift_kink_decay_bandai2_cpu
steps: 2400
