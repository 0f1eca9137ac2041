# The single-mechanism baseline (one hint encoder over global joint positions, as OmniControl), shipped as variant "single".
task: control
data: ${IKMO_CACHE}/data/open+bandai2
base: runs/default/base/final
out: runs/default/control_single
control: {mode: single, pose_rotation_deg: 15.0}
steps: 1000
batch_size: 32
lr: 0.0002
warmup: 100
lr_schedule: cosine
bf16: auto  # native bfloat16 only (AMX, AVX512-BF16, CUDA); emulated it was 14x slower
num_workers: 1
save_every: 250
log_every: 50
seed: 0
