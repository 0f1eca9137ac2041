# Model issue, the learning-rate schedule: the shipped recipe (control_gate_drift_kink_pelvis_cpu.yaml)
# stops at step 3 452 of a 20 000-step cosine, where the rate is still 94 % of its peak. Here the
# cosine ends at 3 452 (decayed to lr_final_ratio 0.1 × lr), the one change. About 55 min on one
# core; run it with --budget and resume with the same command.
task: control
data: ${IKMO_CACHE}/data/open+bandai2
base: python/ikmo/assets/default
out: ${HOME}/ikmo-runs/control_gate_drift_kink_pelvis_decay_cpu
control: {mode: dual, pose_rotation_deg: 15.0, encoder_init: default, feature_hint: true, output_gate: true, hint_path: spline, root_gate: between}
steps: 3452
batch_size: 16
lr: 0.0002
head_lr_mult: 10.0
root_loss_weight: 5.0
traj_loss: 1.0
keyframe_kink_loss: 50.0
keyframe_kink_frame: pelvis
drift_augment: 0.5
warmup: 200
lr_schedule: cosine
bf16: false
num_workers: 0
threads: 1
save_every: 250
log_every: 250
diagnostics: true
seed: 0
