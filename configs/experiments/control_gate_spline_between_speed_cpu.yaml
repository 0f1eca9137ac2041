# Model issue, budgeted CPU run: control_gate_spline_between_cpu.yaml with half the clips played
# 0.8-1.25x as fast (ikmo.data.retime), which on the held-out source lowered Avg.err from 0.315
# to 0.183 m (within noise over 16 takes). At 3 089 steps (2026-12-18) it matched the captions
# worse than without it at 1-2 controlled frames (matching score +0.53, a finding): for the
# held-out check, not for the shipped recipe (docs/training.md).
# Resume with the same command; docs/training.md records how far each session got.
task: control
data: ${IKMO_CACHE}/data/open+bandai2
base: python/ikmo/assets/default
out: ${HOME}/ikmo-runs/control_gate_spline_between_speed_cpu
control: {mode: dual, pose_rotation_deg: 15.0, encoder_init: default, feature_hint: true, output_gate: true, hint_path: spline, root_gate: between}
steps: 20000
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
speed_augment: [0.8, 1.25]
speed_share: 0.5
