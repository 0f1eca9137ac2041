# The shipped default model, stage 1: the text-to-motion denoiser (about 2 h on 2 CPU cores).
task: base
data: ${IKMO_CACHE}/data/open+bandai2
out: runs/default/base
preset: cpu
steps: 10000
batch_size: 32
lr: 0.0002
warmup: 500
lr_schedule: cosine
bf16: auto  # native bfloat16 only (AMX, AVX512-BF16, CUDA); emulated it was 14x slower
num_workers: 1
save_every: 500
log_every: 50
seed: 0
