# Model issue: control_gate_spline_between_bandai2_cpu.yaml with root drift augmentation (drift_augment: 0.5, ikmo.train.drift):
# half the noisy inputs are their clip walked along a bent path (a constant extra turn of up to
# 90 degrees over the clip, 0.6-1.4x the speed), the target staying the clip. Trained only on
# noised real clips, the gate learned that where the noisy motion and the hint disagree the
# motion is right, and in sampling it closed step by step on unseen motions as the chain's own
# motion drifted (docs/training.md, "Why the learned control lost unseen paths").
task: control
data: ${IKMO_CACHE}/data/bandai2
base: python/ikmo/assets/default
out: ${HOME}/ikmo-runs/control_gate_drift_between_bandai2_cpu
control: {mode: dual, pose_rotation_deg: 15.0, encoder_init: default, feature_hint: true, output_gate: true, hint_path: spline, root_gate: between}
steps: 20000
stop_at: 2400
batch_size: 16
lr: 0.0002
head_lr_mult: 10.0
root_loss_weight: 5.0
traj_loss: 1.0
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
