# Model issue: control_gate_spline_between_cpu.yaml trained on to step 5 500 (same schedule, same
# seed; the first 3 452 steps are that run's). At 3 452 steps the pelvis and keyframes were carried
# (Avg.err 0.079 m with Motion Optimization off) but Traj.err(50 cm) was 0.303 against the issue's
# 0.30; this asked whether more steps close it without losing the text at 1-2 given frames.
# They do not (2026-12-18, docs/training.md): at 5 500 steps Avg.err with Motion Optimization off
# is 0.109 m (worse, a finding), Traj.err 0.336, and the text at 1-2 frames matches less.
task: control
data: ${IKMO_CACHE}/data/open+bandai2
base: python/ikmo/assets/default
out: ${HOME}/ikmo-runs/control_gate_spline_between_long_cpu
control: {mode: dual, pose_rotation_deg: 15.0, encoder_init: default, feature_hint: true, output_gate: true, hint_path: spline, root_gate: between}
steps: 20000
# Deterministic: a fresh run or a resumed copy of the 3 452-step run stops at the same weights.
stop_at: 5500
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
