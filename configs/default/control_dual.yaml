# Stage 2: the Motion ControlNet (trajectory + pose encoders) with random pose rotations: the shipped model (~35 min on 2 CPU cores).
task: control
data: ${IKMO_CACHE}/data/open+bandai2
base: runs/default/base/final
out: runs/default/control_dual
control: {mode: dual, pose_rotation_deg: 15.0}
steps: 2000
batch_size: 32
lr: 0.0002
warmup: 200
lr_schedule: cosine
bf16: auto  # native bfloat16 only (AMX, AVX512-BF16, CUDA); emulated it was 14x slower
num_workers: 1
save_every: 250
log_every: 50
seed: 0
