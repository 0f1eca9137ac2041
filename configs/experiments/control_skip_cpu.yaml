# Model issue, budgeted CPU run across sessions: feature hints plus the output skip (a zero-started
# head from the hints straight to the output, learning at 5x the rate), and the root's features
# weighted 20x in the loss (the pelvis path is 3 of 263 dims otherwise). Resume with the same command.
task: control
data: ${IKMO_CACHE}/data/open+bandai2
base: python/ikmo/assets/default
out: ${HOME}/ikmo-runs/control_skip_cpu
control: {mode: dual, pose_rotation_deg: 15.0, encoder_init: default, feature_hint: true, output_skip: true}
steps: 20000
batch_size: 16
lr: 0.0002
head_lr_mult: 5.0
root_loss_weight: 20.0
warmup: 200
lr_schedule: cosine
bf16: false
num_workers: 0
threads: 1
save_every: 250
log_every: 250
diagnostics: true
seed: 0
