# Model issue: control_gate_drift_kink_pelvis_decay_cpu.yaml (the cosine ending at the last step)
# trained on bandai2 alone, for the held-out line; control_gate_drift_kink_bandai2_cpu.yaml is the
# same with the rate near its peak at the stop. About 45 min on one core; resume with the same command.
task: control
data: ${IKMO_CACHE}/data/bandai2
base: python/ikmo/assets/default
out: ${HOME}/ikmo-runs/control_gate_drift_kink_decay_bandai2_cpu
control: {mode: dual, pose_rotation_deg: 15.0, encoder_init: default, feature_hint: true, output_gate: true, hint_path: spline, root_gate: between}
steps: 2400
batch_size: 16
lr: 0.0002
head_lr_mult: 10.0
root_loss_weight: 5.0
traj_loss: 1.0
keyframe_kink_loss: 50.0
keyframe_kink_frame: pelvis
drift_augment: 0.5
warmup: 200
lr_schedule: cosine
bf16: false
num_workers: 0
threads: 1
save_every: 250
log_every: 250
diagnostics: true
seed: 0
