# The ControlNet trained without pose rotations, shipped as variant "no-rotation" (the rotation
# study): configs/experiments/control_gate_drift_kink_norot_cpu.yaml on the base of stage 1,
# the shipped recipe (control_dual.yaml, keyframe-kink term included) with pose_rotation_deg 0,
# so the study compares rotations alone.
task: control
data: ${IKMO_CACHE}/data/open+bandai2
base: runs/default/base/final
out: runs/default/control_norot
control: {mode: dual, pose_rotation_deg: 0.0, encoder_init: default, feature_hint: true, output_gate: true, hint_path: spline, root_gate: between}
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
