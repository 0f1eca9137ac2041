# Model issue, budgeted CPU run across sessions: the ControlNet with feature hints (the controls
# written as the features they decide, ikmo/control_hints.py), encoders at PyTorch's init, copy
# trained. Resume with the same command; docs/training.md records how far each session got.
task: control
data: ${IKMO_CACHE}/data/open+bandai2
base: python/ikmo/assets/default
out: ${HOME}/ikmo-runs/control_hint_cpu
control: {mode: dual, pose_rotation_deg: 15.0, encoder_init: default, feature_hint: true}
steps: 20000
batch_size: 16
lr: 0.0002
warmup: 200
lr_schedule: cosine
bf16: false
num_workers: 0
threads: 1
save_every: 250
log_every: 250
diagnostics: true
seed: 0
