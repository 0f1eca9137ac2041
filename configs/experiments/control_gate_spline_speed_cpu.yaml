# Model issue, budgeted CPU run across sessions: control_gate_spline_cpu.yaml (the lead recipe on
# open+bandai2, no position loss at the keyframes' joints) with half the clips played 0.8-1.25x as
# fast (ikmo.data.retime), which on the held-out source lowered Avg.err from 0.315 to 0.183 m
# (within noise over 16 takes). The candidate for the shipped ControlNet.
# Resume with the same command; docs/training.md records how far each session got.
task: control
data: ${IKMO_CACHE}/data/open+bandai2
base: python/ikmo/assets/default
out: ${HOME}/ikmo-runs/control_gate_spline_speed_cpu
control: {mode: dual, pose_rotation_deg: 15.0, encoder_init: default, feature_hint: true, output_gate: true, hint_path: spline}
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
speed_augment: [0.8, 1.25]
speed_share: 0.5
seed: 0
