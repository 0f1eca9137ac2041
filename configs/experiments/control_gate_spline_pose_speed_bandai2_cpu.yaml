# Model issue, held-out source with speed augmentation: control_gate_spline_pose_bandai2_cpu.yaml
# with half the clips played 0.8-1.25x as fast (ikmo.data.retime), so that the trajectory encoder
# sees paths at speeds bandai2's clips do not have; judged like it on open's sources
# (`ikmo eval --exclude-source bandai2`).
# Model issue, budgeted CPU run across sessions: control_gate_spline_cpu.yaml with the position loss at
# the keyframes' joints too (pose_loss, m^2, root-relative): at step 2 843 the spline run met the pelvis
# (pelvis Traj.err 50 cm 0.072 with Motion Optimization off) but not the keyframes (Traj.err 0.415).
# The spline run: control_gate_cpu.yaml with the root hint on a smooth
# path between the given points (hint_path: spline; linear kinked the velocity at each point).
# Feature hints plus the output gate (per frame, a
# learned weight in [0, 1] moving the root's four features together, and a keyframe's joints,
# towards the hints; zero-started, learning at 10x the rate, told the noise level), the root's
# features weighted 5x and the pelvis position at the trajectory frames (traj_loss, m^2) in the
# loss. Resume with the same command; docs/training.md records how far each session got.
task: control
data: ${IKMO_CACHE}/data/bandai2
base: python/ikmo/assets/default
out: ${HOME}/ikmo-runs/control_gate_spline_pose_speed_bandai2_cpu
control: {mode: dual, pose_rotation_deg: 15.0, encoder_init: default, feature_hint: true, output_gate: true, hint_path: spline}
steps: 20000
batch_size: 16
lr: 0.0002
head_lr_mult: 10.0
root_loss_weight: 5.0
traj_loss: 1.0
pose_loss: 1.0
warmup: 200
lr_schedule: cosine
bf16: false
num_workers: 0
threads: 1
save_every: 250
log_every: 250
diagnostics: true
speed_augment: [0.8, 1.25]
speed_share: 0.5
seed: 0
