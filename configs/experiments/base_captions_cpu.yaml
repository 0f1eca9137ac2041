# Model issue, the text side: the shipped base recipe (configs/default/base.yaml) with half of the
# training captions drawn from those written from the motion (`ikmo data captions DATA` first:
# texts_generated/). The clips' own captions stay the evaluation's fixed set; R-precision before
# and after needs a ControlNet trained on this base. About 3 h on one core: run it with --budget
# and resume with the same command.
task: base
data: ${IKMO_CACHE}/data/open+bandai2
out: ${HOME}/ikmo-runs/base_captions_cpu
preset: cpu
steps: 10000
batch_size: 32
lr: 0.0002
warmup: 500
lr_schedule: cosine
bf16: auto
generated_captions: 0.5
num_workers: 1
save_every: 250
log_every: 50
seed: 0
