"""Facing targets (the body's heading at frames): met on the written file of ``ikmo generate
--facing``, the pelvis path kept; bad headings refused with nothing written."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from ikmo.cli import app
from ikmo.motion_file import MotionFile
from ikmo.skeleton import HUMANML3D

from .kin_fixtures import bone_variation

FACING_FRAMES = (60, 70, 80)
ARGS = ["generate", "--quiet", "--text", "a person walks forward", "--trajectory", "line:length=4", "--length", "120", "--steps", "20"]


def heading_deg(joints: np.ndarray) -> np.ndarray:
    """``[T]`` the way each frame faces (degrees, 0 = +Z, 90 = +X), from the hips and the
    shoulders as HumanML3D's processing defines it (written here from the definition)."""
    names = HUMANML3D.joint_names
    across = (joints[:, names.index("right_hip")] - joints[:, names.index("left_hip")]
              + joints[:, names.index("right_shoulder")] - joints[:, names.index("left_shoulder")])  # fmt: skip
    forward = np.cross(np.array([0.0, 1.0, 0.0]), across)
    return np.degrees(np.arctan2(forward[:, 0], forward[:, 2]))


def wrapped(a: np.ndarray) -> np.ndarray:
    return (np.asarray(a) + 180.0) % 360.0 - 180.0


@pytest.fixture(scope="module")
def walks(tmp_path_factory) -> tuple[MotionFile, MotionFile]:
    folder = tmp_path_factory.mktemp("facing")
    plain, turned = folder / "plain.npz", folder / "turned.npz"
    assert CliRunner().invoke(app, [*ARGS, "-o", str(plain)]).exit_code == 0
    facing = [arg for f in FACING_FRAMES for arg in ("--facing", f"90@{f}")]
    res = CliRunner().invoke(app, [*ARGS, *facing, "-o", str(turned)])
    assert res.exit_code == 0, res.output
    return MotionFile.load(plain), MotionFile.load(turned)


def test_the_written_body_faces_the_heading_on_its_frames_and_keeps_its_path(walks) -> None:
    plain, turned = walks
    frames = list(FACING_FRAMES)
    assert np.abs(wrapped(heading_deg(turned.joints)[frames] - 90.0)).max() <= 2.0
    assert np.abs(wrapped(heading_deg(plain.joints)[frames])).max() <= 45.0  # without the target it faces its path
    assert np.abs(turned.joints[:, 0] - plain.joints[:, 0]).max() < 0.05  # the pelvis stays on its path
    assert bone_variation(turned.joints) < 0.01
    # The turn fades in: a second before the first target the body faces its path again.
    assert np.abs(wrapped(heading_deg(turned.joints)[frames[0] - 20])).max() <= 45.0


@pytest.mark.parametrize(
    ("facing", "message"),
    [
        (["--facing", "ninety@60"], "expected DEGREES@FRAME"),
        (["--facing", "90"], "expected DEGREES@FRAME"),
        (["--facing", "90@500"], "frame 500 is outside the motion"),
        (["--facing", "90@60", "--facing", "45@60"], "frame 60 already has a heading"),
        (["--facing", "nan@60"], "NaN"),
    ],
)
def test_bad_facing_is_refused_and_nothing_is_written(tmp_path, facing, message) -> None:
    out = tmp_path / "m.npz"
    res = CliRunner().invoke(app, [*ARGS, *facing, "-o", str(out)])
    assert res.exit_code == 2, res.output
    assert message in res.output.replace("\n", " "), res.output
    assert not out.exists()


def _standing(frames: int, sway_deg: float = 1.0) -> np.ndarray:
    """A standing pose repeated, its heading swaying by ±``sway_deg`` about 0."""
    from ikmo.agents.geometry import neutral_pose, rot_y

    pose = neutral_pose().astype(np.float64)
    yaw = np.radians(sway_deg) * np.sin(np.arange(frames))
    return np.stack([(pose - pose[0]) @ rot_y(a).T + pose[0] for a in yaw])


def test_facing_back_turns_the_body_round_between_sparse_targets() -> None:
    """180° targets every 20 frames: each target's miss is ±180° give or take the sway, and the
    frames between must face back too, not average +179° and −179° to 0."""
    from ikmo.finish import face_headings

    joints = _standing(101)
    mask = np.zeros(101, bool)
    mask[::20] = True
    out = face_headings(joints, np.full(101, np.pi), mask, HUMANML3D)
    assert np.abs(wrapped(heading_deg(out)[mask] - 180.0)).max() <= 0.5
    assert np.abs(wrapped(heading_deg(out)[10:91] - 180.0)).max() <= 10.0


def test_a_keyframe_near_a_facing_target_keeps_its_pose() -> None:
    from ikmo.finish import face_headings

    joints = _standing(60, 0.0)
    mask = np.zeros(60, bool)
    mask[30] = True
    keys = np.zeros(60, bool)
    keys[35] = True
    out = face_headings(joints, np.full(60, np.pi / 2), mask, HUMANML3D, keys)
    assert abs(wrapped(heading_deg(out)[30] - 90.0)) <= 0.5
    assert np.abs(out[35] - joints[35]).max() < 1e-6  # not turned
    assert abs(wrapped(heading_deg(out)[32])) > 30.0  # while the frames beside the target are
