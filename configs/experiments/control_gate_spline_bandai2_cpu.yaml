# Model issue, which part of the shipped recipe follows unseen paths worse: control_gate_spline_cpu.yaml
# (the root gate on the whole path, no position loss at the keyframes) trained on bandai2 alone, 2 400
# steps, the held-out check of docs/training.md. Against control_gate_spline_between_bandai2_cpu.yaml
# it isolates `root_gate: between`; against control_gate_spline_pose_bandai2_cpu.yaml the pose loss.
task: control
data: ${IKMO_CACHE}/data/bandai2
base: python/ikmo/assets/default
out: ${HOME}/ikmo-runs/control_gate_spline_bandai2_cpu
control: {mode: dual, pose_rotation_deg: 15.0, encoder_init: default, feature_hint: true, output_gate: true, hint_path: spline}
steps: 20000
stop_at: 2400
batch_size: 16
lr: 0.0002
head_lr_mult: 10.0
root_loss_weight: 5.0
traj_loss: 1.0
warmup: 200
lr_schedule: cosine
bf16: false
num_workers: 0
threads: 1
save_every: 250
log_every: 250
diagnostics: true
seed: 0
