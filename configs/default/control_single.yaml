# The single-mechanism baseline (one hint encoder over global joint positions, as OmniControl),
# shipped as variant "single": configs/experiments/control_single_cpu.yaml on the base of stage 1,
# the shipped ControlNet's optimisation and step count, none of IKMo's own parts.
task: control
data: ${IKMO_CACHE}/data/open+bandai2
base: runs/default/base/final
out: runs/default/control_single
control: {mode: single, pose_rotation_deg: 15.0, encoder_init: default}
steps: 20000  # the cosine schedule's length; the run stops (resumably) at stop_at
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
