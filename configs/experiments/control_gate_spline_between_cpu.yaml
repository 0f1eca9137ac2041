# Model issue, budgeted CPU run: control_gate_spline_cpu.yaml with the root gate only from the
# start to the last given point (root_gate: between). The spline gate lost R-precision where one
# or two points are given (top-1 0.757 against 0.859), likely because its root gate (about 0.45)
# pulled the motion after the last point towards the hint's standing still.
# Resume with the same command (--budget 80m took it to step 3 452 on one core); docs/training.md
# records how far each session got.
task: control
data: ${IKMO_CACHE}/data/open+bandai2
base: python/ikmo/assets/default
out: ${HOME}/ikmo-runs/control_gate_spline_between_cpu
control: {mode: dual, pose_rotation_deg: 15.0, encoder_init: default, feature_hint: true, output_gate: true, hint_path: spline, root_gate: between}
steps: 20000
# The candidate evaluated on 2026-12-18 (docs/training.md); the run is deterministic, so resuming
# to this step remakes it. Raise it (or set 0) to train on.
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
