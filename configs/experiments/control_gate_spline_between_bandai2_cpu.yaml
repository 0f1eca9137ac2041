# Model issue, held-out source for the shipped recipe: control_gate_spline_between_cpu.yaml trained
# on bandai2 alone, so the open corpus (CMU and the other open sources) is a source the ControlNet
# never saw; evaluated on open's test split (`ikmo eval --data $IKMO_CACHE/data/open`). The frozen
# base is the shipped one (open+bandai2's train split): the held-out part is the learned control.
# 2 400 steps, as the earlier held-out run (control_gate_spline_pose_bandai2_cpu.yaml, 2 389).
task: control
data: ${IKMO_CACHE}/data/bandai2
base: python/ikmo/assets/default
out: ${HOME}/ikmo-runs/control_gate_spline_between_bandai2_cpu
control: {mode: dual, pose_rotation_deg: 15.0, encoder_init: default, feature_hint: true, output_gate: true, hint_path: spline, root_gate: between}
steps: 20000
stop_at: 2400
batch_size: 16
lr: 0.0002
head_lr_mult: 10.0
root_loss_weight: 5.0
traj_loss: 1.0
warmup: 200
lr_schedule: cosine
bf16: false
num_workers: 0
threads: 1
save_every: 250
log_every: 250
diagnostics: true
seed: 0
