# Model issue: the shipped recipe (configs/default/control_dual.yaml, with the keyframe-kink term)
# without pose rotations, to become the `no-rotation` variant beside it, so that the rotation study
# (`ikmo eval --rotations`) compares rotations alone again. Resume with the same command.
task: control
data: ${IKMO_CACHE}/data/open+bandai2
base: python/ikmo/assets/default
out: ${HOME}/ikmo-runs/control_gate_drift_kink_norot_cpu
control: {mode: dual, pose_rotation_deg: 0.0, encoder_init: default, feature_hint: true, output_gate: true, hint_path: spline, root_gate: between}
steps: 20000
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
