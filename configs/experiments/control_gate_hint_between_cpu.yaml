# Model issue: control_gate_spline_between_cpu.yaml with a gate that reads the hint
# alone (gate_reads: hint: masks, flags and the noise level, not the copy's hidden state). The
# hidden-state gate of the shipped recipe, trained on bandai2 alone, opened its root to about 0.5
# on the open corpus's motions (0.9 on bandai2's) and the pelvis drifted metres from a path its
# hint walks to 3 cm; forced open, the same ControlNet followed it to 3 cm (docs/training.md,
# "Why the learned control lost unseen paths").
task: control
data: ${IKMO_CACHE}/data/open+bandai2
base: python/ikmo/assets/default
out: ${HOME}/ikmo-runs/control_gate_hint_between_cpu
control: {mode: dual, pose_rotation_deg: 15.0, encoder_init: default, feature_hint: true, output_gate: true, hint_path: spline, root_gate: between, gate_reads: hint}
steps: 20000
stop_at: 3452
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
