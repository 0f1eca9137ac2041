# Stage 2: the shipped Motion ControlNet (trajectory + pose encoders, pose rotations up to 15°) with
# feature hints, the output gate (the root only from the start to the last given point), a spline
# root hint, root drift augmentation (half the noisy inputs made from their clip walked along a
# bent path, so the gate keeps trusting the hint where the sampler's own motion drifts) and the
# keyframe-kink term (the predicted pose's error may not jump at a keyframe against the frames
# beside it): configs/experiments/control_gate_drift_kink_pelvis_cpu.yaml on the base of stage 1.
# About 55 min on an idle CPU core (1 step/s at batch 16). Its record: docs/training.md.
task: control
data: ${IKMO_CACHE}/data/open+bandai2
base: runs/default/base/final
out: runs/default/control_dual
control: {mode: dual, pose_rotation_deg: 15.0, encoder_init: default, feature_hint: true, output_gate: true, hint_path: spline, root_gate: between}
steps: 20000  # the cosine schedule's length; the run stops (resumably) at stop_at
stop_at: 3452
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
