# The GPU recipe (scripts/train_gpu.sh): the Motion ControlNet from the shipped base, on the lent
# device, from a pack (`ikmo data pack`). The budget (--minutes) ends the run; the learning rate
# stays constant after warm-up, because the step it would decay towards is not known in advance.
task: control
data: .gpu/pack.safetensors
base: python/ikmo/assets/default
out: runs/gpu/control
# The shipped CPU recipe (configs/default/control_dual.yaml: feature hints on a spline path, the
# output gate with the root up to the last given point, root drift augmentation, the
# keyframe-kink term), so the GPU's thousands of steps continue the CPU measurements.
control: {mode: dual, pose_rotation_deg: 15.0, encoder_init: default, feature_hint: true, output_gate: true, hint_path: spline, root_gate: between}
head_lr_mult: 10.0
root_loss_weight: 5.0
traj_loss: 1.0
keyframe_kink_loss: 50.0
keyframe_kink_frame: pelvis
drift_augment: 0.5
steps: 100000
batch_size: 128
lr: 0.0002
warmup: 500
lr_schedule: constant
bf16: auto  # on for the GPU's bfloat16
num_workers: 8
save_every: 1000
log_every: 100
seed: 0
