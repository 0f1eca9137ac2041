# Model issue: the single-mechanism baseline (one hint encoder over the global joint positions of
# the pelvis and the keyframes' joints, as OmniControl) trained for as many steps as the shipped
# ControlNet, with its optimisation (batch, learning rates, schedule, seed: control_dual.yaml) and
# none of IKMo's own parts (no feature hints, no output gate, plain x0 loss). The shipped `single`
# variant had 1 000 steps at batch 32 with its copy frozen. Resume with the same command.
task: control
data: ${IKMO_CACHE}/data/open+bandai2
base: python/ikmo/assets/default
out: ${HOME}/ikmo-runs/control_single_cpu
control: {mode: single, pose_rotation_deg: 15.0, encoder_init: default}
steps: 20000
stop_at: 3452
batch_size: 16
lr: 0.0002
head_lr_mult: 10.0
warmup: 200
lr_schedule: cosine
bf16: false
num_workers: 0
threads: 1
save_every: 250
log_every: 250
diagnostics: true
seed: 0
