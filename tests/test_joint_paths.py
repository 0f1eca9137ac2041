"""Any joint on a path (world and body frame), on what a user receives: the written file of
``ikmo generate --body-path`` and the API's finished motions; the kernels' path term against
the torch twin; bad path input refused with nothing written."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from ikmo import kinematics
from ikmo.cli import app
from ikmo.errors import SpecError
from ikmo.motion_file import MotionFile
from ikmo.pipeline import IKMoPipeline
from ikmo.skeleton import HUMANML3D
from ikmo.spec import MotionSpec

from .kin_fixtures import bone_variation

NAMES = HUMANML3D.joint_names
WRIST = NAMES.index("right_wrist")
CIRCLE_FRAMES = np.arange(30, 70)  # 2 s at 20 fps


def circle_rows() -> np.ndarray:
    """``[40, 4]`` frame, x, y, z: the right wrist on a 30 cm circle in front of the chest
    (body frame: x left, y up from the pelvis, z forward)."""
    a = np.linspace(0, 2 * np.pi, len(CIRCLE_FRAMES))
    return np.stack([CIRCLE_FRAMES, -0.2 + 0.15 * np.cos(a), 0.35 + 0.15 * np.sin(a), np.full(len(a), 0.35)], axis=-1)


def body_frame(m: MotionFile) -> np.ndarray:
    """``[T, J, 3]`` the file's joints relative to its pelvis, turned by the root heading its
    features integrate (HumanML3D: the y-rotation 2a with a the summed rotation velocity)."""
    rv = m.features[:, 0].astype(np.float64)
    a = np.concatenate([[0.0], np.cumsum(rv[:-1])])
    c, s = np.cos(2 * a)[:, None], np.sin(2 * a)[:, None]
    v = m.joints.astype(np.float64) - m.joints[:, :1]
    return np.stack([v[..., 0] * c + v[..., 2] * s, v[..., 1], -v[..., 0] * s + v[..., 2] * c], axis=-1)




@pytest.fixture(scope="module")
def circle_file(tmp_path_factory) -> np.ndarray:
    path = tmp_path_factory.mktemp("paths") / "circle.npy"
    np.save(path, circle_rows())
    return path


@pytest.fixture(scope="module")
def wrist_motion(circle_file, tmp_path_factory) -> MotionFile:
    out = tmp_path_factory.mktemp("wrist") / "walk.npz"
    res = CliRunner().invoke(app, ["generate", "--quiet", "--text", "a person walks forward", "--trajectory", "line:length=3",
                                   "--length", "196", "--body-path", f"right_wrist:{circle_file}", "-o", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    return MotionFile.load(out)


def test_a_wrist_circles_in_front_of_the_chest_while_walking_a_line(wrist_motion: MotionFile) -> None:
    m = wrist_motion
    rows = circle_rows()
    wrist = body_frame(m)[rows[:, 0].astype(int), WRIST]
    err = np.linalg.norm(wrist - rows[:, 1:], axis=-1)
    assert err.max() <= 0.02, err.round(3)
    pelvis = np.linalg.norm(m.joints[m.traj_mask, 0] - m.traj[m.traj_mask], axis=-1)
    assert pelvis.max() <= 0.02, pelvis.max()
    travelled = np.linalg.norm(m.joints[-1, 0, [0, 2]] - m.joints[0, 0, [0, 2]])
    assert travelled > 2.9, travelled  # it walked the line
    assert bone_variation(m.joints) < 0.01
    assert np.abs(kinematics.recover_joints(m.features) - m.joints).max() < 1e-3
    assert m.meta["spec"]["body_paths"][0]["joint"] == "right_wrist"


@pytest.fixture(scope="module")
def pipe() -> IKMoPipeline:
    return IKMoPipeline.from_pretrained()


def test_a_foot_target_per_step_is_met(pipe: IKMoPipeline) -> None:
    """Six steps of a walk: each planted foot moved 8 cm outwards and 5 cm forwards of where
    the free walk put it, as world-frame targets (stepping stones)."""
    from ikmo.generate import build_spec

    base = build_spec("a person walks forward", trajectory="line:length=3", length=196)
    free = pipe.generate_spec(base)[0]
    feet = {"left_foot": NAMES.index("left_foot"), "right_foot": NAMES.index("right_foot")}
    steps = []
    for name, j in feet.items():
        low = free.joints[:, j, 1]
        speed = np.r_[np.inf, np.linalg.norm(np.diff(free.joints[:, j], axis=0), axis=-1)]
        planted = np.flatnonzero((low < low.min() + 0.05) & (speed < 0.02))
        for run in np.split(planted, np.flatnonzero(np.diff(planted) > 1) + 1):
            if len(run):
                steps.append((int(run[len(run) // 2]), name))
    steps = sorted(steps)[:6]
    assert len(steps) == 6 and len({n for _, n in steps}) == 2, steps
    paths = []
    for frame, name in steps:
        side = 1.0 if name == "left_foot" else -1.0  # +x is the body's left at the start, facing +z
        target = free.joints[frame, feet[name]] + np.array([0.08 * side, 0.0, 0.05])
        paths.append({"joint": name, "frames": [frame], "points": [target.tolist()]})
    spec = MotionSpec.from_data({**base.model_dump(mode="json"), "joint_paths": paths})
    m = pipe.generate_spec(spec)[0]
    for (frame, name), path in zip(steps, paths, strict=True):
        err = np.linalg.norm(m.joints[frame, feet[name]] - np.asarray(path["points"][0]))
        assert err <= 0.02, (frame, name, err)
    pelvis = np.linalg.norm(m.joints[m.traj_mask, 0] - m.traj[m.traj_mask], axis=-1)
    assert pelvis.max() <= 0.02
    assert bone_variation(m.joints) < 0.01


def test_the_path_term_of_rust_and_the_torch_twin_agree() -> None:
    rng = np.random.default_rng(3)
    b, t = 2, 30
    z = torch.from_numpy(rng.standard_normal((b, t, 263)).astype(np.float32) * 0.3)
    mean, std = torch.zeros(263), torch.ones(263)
    traj = torch.from_numpy(rng.standard_normal((b, t, 3)).astype(np.float32))
    tm = torch.from_numpy(rng.random((b, t)) < 0.3)
    poses = torch.from_numpy(rng.standard_normal((b, t, 22, 3)).astype(np.float32))
    pm = torch.from_numpy(rng.random((b, t)) < 0.1)
    body_mask = torch.from_numpy(rng.random((b, t, 22)) < 0.1)
    body_mask[..., 0] = False
    paths = {
        "world_path": torch.from_numpy(rng.standard_normal((b, t, 22, 3)).astype(np.float32)),
        "world_path_mask": torch.from_numpy(rng.random((b, t, 22)) < 0.1),
        "body_path": torch.from_numpy(rng.standard_normal((b, t, 22, 3)).astype(np.float32) * 0.3),
        "body_path_mask": body_mask,
    }
    rust = kinematics.guidance_grad(z, mean, std, traj, tm, poses, pm, backend="rust", paths=paths)
    twin = kinematics.guidance_grad(z, mean, std, traj, tm, poses, pm, backend="torch", paths=paths)
    assert float(rust.l_traj.min()) > 0
    for a, c in zip(rust, twin, strict=True):
        assert torch.allclose(a, c, atol=1e-5), float((a - c).abs().max())


def test_the_fused_descent_meets_a_body_path_as_the_twin_loop_does() -> None:
    from ikmo.control import Controls
    from ikmo.diffusion.guidance import GuidanceConfig, MotionOptimization

    rows = circle_rows()
    spec = MotionSpec.from_data({"prompt": "walks", "length": 80,
                                 "body_paths": [{"joint": "right_wrist", "frames": rows[:, 0].astype(int).tolist(),
                                                 "points": rows[:, 1:].tolist()}]})  # fmt: skip
    controls: Controls = spec.to_controls()
    mean, std = torch.zeros(263), torch.ones(263)
    target = torch.from_numpy(rows[:, 1:]).float()

    def miss(x: torch.Tensor) -> float:
        return float((kinematics.body_positions(x)[0, rows[:, 0].astype(int), WRIST] - target).norm(dim=-1).max())

    start = torch.zeros(1, 80, 263)
    out = {}
    for backend in ("rust", "torch"):
        guide = MotionOptimization(GuidanceConfig(backend=backend), controls, mean, std, HUMANML3D)
        out[backend] = miss(guide._descend(start.clone(), torch.full((1, 1, 1), 2.0), 100, True))
    assert abs(out["rust"] - out["torch"]) < 1e-4, out
    assert out["rust"] < 0.05 * miss(start), out  # the smoothing keeps the path frames' own update


@pytest.mark.parametrize(
    ("arg", "rows", "message"),
    [
        ("rite_wrist:{f}", None, "the joints are: pelvis, left_hip"),
        ("right_wrist:{f}", "nan", "row 3 holds NaN"),
        ("right_wrist:{f}", "outside", "frame 530 is outside the motion"),
        ("right_wrist:{f}", "fraction", "frames are whole numbers"),
        ("right_wrist:{f}", "cm", "metres, not cm?"),
        ("right_wrist", None, "expected JOINT:FILE"),
        ("right_wrist:{missing}", None, "no such path file"),
    ],
)
def test_bad_path_input_is_refused_and_nothing_is_written(tmp_path, arg, rows, message) -> None:
    data = circle_rows()
    if rows == "nan":
        data[3, 2] = np.nan
    elif rows == "outside":
        data[:, 0] += 500
    elif rows == "fraction":
        data[0, 0] = 0.5
    elif rows == "cm":
        data[:, 1:] *= 100
    np.save(tmp_path / "p.npy", data)
    out = tmp_path / "out.npz"
    res = CliRunner().invoke(app, ["generate", "--quiet", "--text", "a person walks", "--trajectory", "line:length=3",
                                   "--body-path", arg.format(f=tmp_path / "p.npy", missing=tmp_path / "nope.npy"),
                                   "-o", str(out)])  # fmt: skip
    assert res.exit_code == 2, res.output
    assert message in res.output.replace("\n", " "), res.output
    assert not out.exists()


def test_path_files_read_as_rows_per_frame_csv_and_json(tmp_path) -> None:
    from ikmo.joint_paths import load_joint_path

    np.save(tmp_path / "a.npy", np.array([[0.0, 1.0, 0.2], [0.1, 1.0, 0.2]]))
    (tmp_path / "b.csv").write_text("frame,x,y,z\n4,0.0,1.0,0.2\n9,0.1,1.0,0.2\n")
    (tmp_path / "c.json").write_text('{"frames": [4, 9], "points": [[0.0, 1.0, 0.2], [0.1, 1.0, 0.2]]}')
    assert load_joint_path(f"head:{tmp_path / 'a.npy'}").frames == [0, 1]
    for name in ("b.csv", "c.json"):
        p = load_joint_path(f"head:{tmp_path / name}")
        assert p.frames == [4, 9] and p.points[1] == (0.1, 1.0, 0.2)
    with pytest.raises(SpecError, match="pelvis cannot have a body-relative path"):
        MotionSpec.from_data({"prompt": "x", "length": 20, "body_paths": [{"joint": "pelvis", "frames": [1], "points": [[0, 0, 0]]}]})
    with pytest.raises(SpecError, match="already sets head at frame 4"):
        MotionSpec.from_data({"prompt": "x", "length": 20, "joint_paths": [
            {"joint": "head", "frames": [4], "points": [[0, 1.6, 0]]}, {"joint": "head", "frames": [4], "points": [[0, 1.6, 0.1]]}]})


def test_a_path_alone_is_followed(pipe: IKMoPipeline) -> None:
    """No trajectory and no keyframe, only a body path: Motion Optimization still runs (it was
    skipped when neither of the paper's two controls was given)."""
    from ikmo.pipeline import GenerationOptions

    rows = circle_rows()
    spec = MotionSpec.from_data({"prompt": "a person stands", "length": 80, "body_paths": [
        {"joint": "right_wrist", "frames": rows[:, 0].astype(int).tolist(), "points": rows[:, 1:].tolist()}]})  # fmt: skip
    frames = rows[:, 0].astype(int)
    m = pipe.generate_spec(spec, options=GenerationOptions(steps=20))[0]
    err = np.linalg.norm(body_frame(m)[frames, WRIST] - rows[:, 1:], axis=-1)
    assert err.max() <= 0.02, err.max()
    # ... and by the sampler itself, not only by finishing's limb bending.
    gen = pipe.generate([spec.prompt], [spec.length], spec.to_controls(), GenerationOptions(steps=20))
    raw = kinematics.body_positions(torch.from_numpy(gen.raw_features))[0, frames, WRIST].numpy()
    assert np.linalg.norm(raw - rows[:, 1:], axis=-1).max() <= 0.02


def test_a_far_foot_target_moves_the_body_forward_not_into_the_floor() -> None:
    """A foot target 2 m ahead on the floor, no trajectory: the body is carried to it, the
    pelvis at its height and the other foot above the floor."""
    from ikmo.agents.geometry import neutral_pose
    from ikmo.reach import reach_paths

    pose = neutral_pose().astype(np.float64)
    joints = np.repeat(pose[None], 40, axis=0)
    foot = NAMES.index("left_foot")
    targets = np.zeros_like(joints)
    mask = np.zeros((40, 22), bool)
    targets[20, foot] = pose[foot] + [0.0, 0.0, 2.0]
    mask[20, foot] = True
    out = reach_paths(joints, HUMANML3D, targets, mask)
    assert np.linalg.norm(out[20, foot] - targets[20, foot]) < 0.005
    assert abs(out[20, 0, 1] - pose[0, 1]) < 0.01  # the pelvis neither sinks nor rises
    assert out[20, NAMES.index("right_foot"), 1] > -0.01
