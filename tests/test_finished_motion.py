"""What a user receives from the shipped model is the finished motion: checked on the written
files (the CLI) and on the Python API's results, for the dual model and the single variant.

The case is the README's kind of request: a 2 m circle and one real HumanML3D pose (a frame of
a reference motion, its pelvis moved to x = z = 0) as a keyframe at frame 60."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from ikmo import kinematics
from ikmo.cli import app
from ikmo.motion_file import MotionFile
from ikmo.pipeline import GenerationOptions, IKMoPipeline
from ikmo.skeleton import HUMANML3D
from ikmo.spec import MotionSpec

from .test_blender_addon import HAS_BPY, from_blender

KEY_FRAME = 60
LEFT_ARM = ("left_elbow", "left_wrist")


@pytest.fixture(scope="module")
def real_pose(shared: Path) -> np.ndarray:
    path = shared / "reference" / "humanml3d" / "new_joints" / "012314.npy"
    if not path.is_file():
        pytest.skip(f"needs {path}")
    pose = np.load(path)[60].astype(np.float32)
    return pose - pose[:1] * np.array([1, 0, 1], np.float32)


@pytest.fixture(scope="module")
def pose_file(real_pose: np.ndarray, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("pose") / "pose.npy"
    np.save(path, real_pose)
    return path


def _spec(real_pose: np.ndarray, **keyframe) -> MotionSpec:
    from ikmo.generate import build_spec

    base = build_spec("a person walks in a circle", trajectory="circle:radius=2", keyframes=[])
    kf = {"frame": KEY_FRAME, "pose": real_pose.tolist(), **keyframe}
    return MotionSpec.from_data({**base.model_dump(mode="json"), "keyframes": [kf]})


def assert_finished(m: MotionFile) -> None:
    """The acceptance checks of a finished motion, on what was written."""
    assert m.meta["format_version"] == 2 and m.meta["rigid"] is True
    for t in np.flatnonzero(m.pose_mask):
        err = np.linalg.norm(m.joints[t] - m.poses[t], axis=-1)[m.joint_mask[t]]
        assert err.mean() < 0.02 and err.max() < 0.05, (t, err.round(3))
    traj_err = np.linalg.norm(m.joints[m.traj_mask, 0] - m.traj[m.traj_mask], axis=-1)
    assert traj_err.max() < 0.02, traj_err.max()
    recovered = kinematics.recover_joints(m.features)
    assert np.abs(recovered - m.joints).max() < 1e-3
    parents = np.asarray(HUMANML3D.parents)
    child = np.arange(len(parents))[parents >= 0]
    bones = np.linalg.norm(m.joints[:, child] - m.joints[:, parents[child]], axis=-1)
    assert ((bones.max(0) - bones.min(0)) / bones.mean(0)).max() < 0.01
    feet = list(HUMANML3D.feet_left) + list(HUMANML3D.feet_right)
    free = ~np.asarray(m.pose_mask, bool)  # a keyframe's own frame is the user's pose
    assert m.joints[free][:, feet, 1].min() > -1e-3, m.joints[free][:, feet, 1].min()  # no foot through the floor


@pytest.fixture(scope="module")
def cli_motion(pose_file: Path, tmp_path_factory) -> tuple[MotionFile, Path]:
    out = tmp_path_factory.mktemp("cli")
    res = CliRunner().invoke(app, ["generate", "--quiet", "--text", "a person walks in a circle", "--trajectory", "circle:radius=2",
                                   "--keyframe", f"{pose_file}@{KEY_FRAME}", "-o", str(out / "out.npz"), "--bvh", str(out / "out.bvh")])  # fmt: skip
    assert res.exit_code == 0, res.output
    return MotionFile.load(out / "out.npz"), out / "out.bvh"


def test_the_written_file_is_the_finished_motion(cli_motion) -> None:
    motion, _ = cli_motion
    assert motion.pose_mask[KEY_FRAME] and motion.traj_mask.all()
    assert_finished(motion)


@pytest.mark.parametrize("variant", [None, "single"])
def test_the_python_api_returns_the_same_finished_motion(real_pose, variant, tmp_path) -> None:
    pipe = IKMoPipeline.from_pretrained(variant=variant)
    assert pipe.objective == ("joints" if variant == "single" else "ikmo")
    (motion,) = pipe.generate_spec(_spec(real_pose), options=GenerationOptions(progress=False))
    assert motion.meta["optimization"]["objective"] == pipe.objective
    assert_finished(MotionFile.load(motion.save(tmp_path / "api.npz")))


def test_the_finishing_steps_keep_the_samplers_keyframe_and_path(real_pose) -> None:
    """The later stages do not undo the earlier: the raw sampler output meets the controls, and
    so does the finished motion, while its bones were stretched and are now rigid."""
    pipe = IKMoPipeline.from_pretrained()
    spec = _spec(real_pose)
    controls = spec.to_controls()
    gen = pipe.generate([spec.prompt], [spec.length], controls, GenerationOptions(progress=False))
    traj, traj_mask = controls.traj[0].numpy(), controls.traj_mask[0].numpy()
    placed = kinematics.align_pose(gen.raw_joints[0], controls.poses[0].numpy(), controls.pose_mask[0].numpy(), traj, traj_mask)
    raw_err = np.linalg.norm(gen.raw_joints[0, KEY_FRAME] - placed[KEY_FRAME], axis=-1)
    fin_err = np.linalg.norm(gen.joints[0, KEY_FRAME] - placed[KEY_FRAME], axis=-1)
    assert fin_err.mean() <= raw_err.mean() + 0.005 and fin_err.max() < 0.05
    raw_path = np.linalg.norm(gen.raw_joints[0, :, 0] - traj, axis=-1)[traj_mask]
    fin_path = np.linalg.norm(gen.joints[0, :, 0] - traj, axis=-1)[traj_mask]
    assert (fin_path <= raw_path + 0.005).all() and fin_path.max() < 0.02
    # Away from the controls the finished pelvis stays near the sampler's (the whole motion is
    # controlled here, so compare the pelvis height, which only the fit and the path move).
    assert np.abs(gen.joints[0, :, 0, 1] - gen.raw_joints[0, :, 0, 1]).max() < 0.05


def test_sample_i_of_a_batch_is_the_single_run_with_seed_plus_i(tiny_steps_pipeline, real_pose, tmp_path) -> None:
    pipe, opts = tiny_steps_pipeline
    spec = _spec(real_pose)
    controls = spec.to_controls()
    batch_noise = pipe.noise_source([7, 8, 9, 10], spec.length)()
    single_noise = pipe.noise_source([9], spec.length)()
    assert torch.equal(batch_noise[2], single_noise[0])
    batch = pipe.generate([spec.prompt] * 4, [spec.length] * 4, controls.repeat(4), replace(opts, seed=7))
    single = pipe.generate([spec.prompt], [spec.length], controls, replace(opts, seed=9))
    assert batch.seeds == [7, 8, 9, 10] and single.seeds == [9]
    np.testing.assert_allclose(batch.joints[2], single.joints[0], atol=1e-5, rtol=0)
    # ... and through the command line: out_2 of -n 4 --seed 7 is the file of --seed 9.
    args = ["generate", "--quiet", "--text", spec.prompt, "--trajectory", "circle:radius=2", "--steps", "5"]
    assert CliRunner().invoke(app, [*args, "-n", "4", "--seed", "7", "-o", str(tmp_path / "b.npz")]).exit_code == 0
    assert CliRunner().invoke(app, [*args, "--seed", "9", "-o", str(tmp_path / "s.npz")]).exit_code == 0
    b, s = MotionFile.load(tmp_path / "b_2.npz"), MotionFile.load(tmp_path / "s.npz")
    assert b.meta["seed"] == s.meta["seed"] == 9
    np.testing.assert_allclose(b.joints, s.joints, atol=1e-5, rtol=0)


@pytest.fixture(scope="module")
def tiny_steps_pipeline():
    return IKMoPipeline.from_pretrained(), GenerationOptions(steps=5, progress=False)


def test_guessed_joints_are_not_enforced(real_pose) -> None:
    """A keyframe whose left elbow and wrist are marked guessed gives the motion of the same
    keyframe with those joints left out, whatever the guess; the seen joints are met."""
    pipe = IKMoPipeline.from_pretrained()
    opts = GenerationOptions(progress=False)
    names = list(HUMANML3D.joint_names)
    arm = [names.index(n) for n in LEFT_ARM]
    wrong = real_pose.copy()
    shoulder = wrong[names.index("left_shoulder")]
    c, s = np.cos(np.radians(150)), np.sin(np.radians(150))
    turn = np.array([[1, 0, 0], [0, c, -s], [0, s, c]], np.float32)  # the arm swung up about the shoulder
    wrong[arm] = (wrong[arm] - shoulder) @ turn.T + shoulder
    (guessed,) = pipe.generate_spec(_spec(wrong, guessed_joints=list(LEFT_ARM)), options=opts)
    left_out = [j not in arm for j in range(22)]
    (without,) = pipe.generate_spec(_spec(real_pose, joint_mask=left_out), options=opts)
    assert np.abs(guessed.joints - without.joints).max() < 0.01
    placed_wrong = guessed.poses[KEY_FRAME]
    assert np.linalg.norm(guessed.joints[KEY_FRAME, arm] - placed_wrong[arm], axis=-1).min() > 0.2  # the guess is not met
    seen = np.linalg.norm(guessed.joints[KEY_FRAME] - placed_wrong, axis=-1)[left_out]
    assert seen.max() < 0.02, seen.round(3)
    assert not guessed.joint_mask[KEY_FRAME, arm].any() and guessed.joint_mask[KEY_FRAME, left_out].all()


BVH_DRIVER = textwrap.dedent(
    r'''
    import json, sys
    import bpy
    job = json.load(open(sys.argv[1]))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.context.scene.render.fps = 20
    assert bpy.ops.import_anim.bvh(filepath=job["bvh"], update_scene_fps=True) == {"FINISHED"}
    arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    start, end = (int(round(x)) for x in arm.animation_data.action.frame_range)
    out = []
    for f in range(start, end + 1):
        bpy.context.scene.frame_set(f)
        out.append([list(arm.matrix_world @ arm.pose.bones[n].head) for n in job["names"]])
    json.dump(out, open(sys.argv[2], "w"))
    '''
)


@pytest.mark.blender
@pytest.mark.skipif(not HAS_BPY, reason="needs Blender as a Python module: pip install 'bpy==4.5.*' (Python 3.11)")
def test_blenders_bvh_importer_reproduces_the_written_joints(cli_motion, tmp_path) -> None:
    motion, bvh = cli_motion
    (tmp_path / "job.json").write_text(json.dumps({"bvh": str(bvh), "names": list(HUMANML3D.joint_names)}))
    (tmp_path / "driver.py").write_text(BVH_DRIVER)
    env = {**os.environ, "BLENDER_USER_SCRIPTS": str(tmp_path / "scripts"), "BLENDER_USER_CONFIG": str(tmp_path / "config")}
    proc = subprocess.run([sys.executable, str(tmp_path / "driver.py"), str(tmp_path / "job.json"), str(tmp_path / "out.json")],
                          env=env, capture_output=True, text=True, timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    imported = from_blender(np.asarray(json.loads((tmp_path / "out.json").read_text())))
    assert imported.shape == motion.joints.shape
    err = np.linalg.norm(imported - motion.joints, axis=-1)
    assert err.max() < 0.01, (err.max(), HUMANML3D.joint_names[int(err.max(0).argmax())])


def test_pinning_the_pelvis_keeps_the_height_a_keyframe_gives_it(shared: Path) -> None:
    """A keyframe between two trajectory points that the sampler met too low: pinning the
    pelvis onto the points lifts the frames around them, but not the keyframe, whose pose sets
    how high its pelvis is (it lifted a crouching keyframe 16 cm off the floor in the
    evaluation before). The points are still met."""
    from ikmo.finish import finish_motion

    path = shared / "reference" / "humanml3d" / "new_joints" / "012314.npy"
    if not path.is_file():
        pytest.skip(f"needs {path}")
    joints = np.load(path)[:81].astype(np.float32)
    features = kinematics.features_from_joints(joints)
    motion = kinematics.recover_joints(features)
    frames = len(features)
    traj, traj_mask = np.zeros((frames, 3), np.float32), np.zeros(frames, bool)
    for t in (40, 60):  # the sampler left the pelvis 15 cm below these points
        traj[t], traj_mask[t] = motion[t, 0] + np.array([0.0, 0.15, 0.0], np.float32), True
    poses, pose_mask = np.zeros((frames, 22, 3), np.float32), np.zeros(frames, bool)
    poses[50], pose_mask[50] = motion[50], True  # ... and met the keyframe between them
    _, finished = finish_motion(features, HUMANML3D, traj=traj, traj_mask=traj_mask, poses=poses, pose_mask=pose_mask,
                                options=None)  # fmt: skip
    assert np.abs(finished[traj_mask, 0] - traj[traj_mask]).max() < 0.01
    assert abs(finished[50, 0, 1] - motion[50, 0, 1]) < 0.01
    assert finished[45, 0, 1] - motion[45, 0, 1] > 0.03  # the frames nearer a point still follow it


def test_finishing_lifts_sunk_feet_out_of_the_floor_unless_told_not_to(shared: Path) -> None:
    """A sampler output standing 3 cm too low (planted feet in the floor): the finished motion
    has no foot under it, and ``FinishOptions(floor=False)`` leaves the feet where they were."""
    from ikmo.finish import FinishOptions, finish_motion

    path = shared / "reference" / "humanml3d" / "new_joints" / "012314.npy"
    if not path.is_file():
        pytest.skip(f"needs {path}")
    joints = np.load(path)[:81].astype(np.float32)
    features = kinematics.features_from_joints(joints)
    features[:, HUMANML3D.slices.root_height] -= 0.03
    ric = HUMANML3D.slices.ric
    features[:, ric] = (features[:, ric].reshape(len(features), -1, 3) - np.array([0, 0.03, 0], np.float32)).reshape(len(features), -1)
    feet = list(HUMANML3D.feet_left) + list(HUMANML3D.feet_right)
    _, lifted = finish_motion(features, HUMANML3D)
    _, left = finish_motion(features, HUMANML3D, options=FinishOptions(floor=False))
    assert lifted[:, feet, 1].min() > -1e-3
    assert left[:, feet, 1].min() < -0.02
    np.testing.assert_allclose(lifted[:, 0], left[:, 0], atol=1e-6)  # the pelvis is not what moves
