"""Motion Design Agent without a camera: pose files, the landmark mapping, uprighting, timing,
facing, captions, and the rigid-bone directions against a real HumanML3D motion."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ikmo.agents import estimators as E
from ikmo.agents import geometry as g
from ikmo.agents.captions import describe_pose
from ikmo.agents.keyframes import frames_needed, load_pose, orient_pose, parse_keyframe_arg, place_frames
from ikmo.agents.poses import library_pose, names
from ikmo.agents.trajectory import parse_inline
from ikmo.errors import MissingResourceError, ShapeError, SpecError
from ikmo.skeleton import HUMANML3D

J = {n: i for i, n in enumerate(HUMANML3D.joint_names)}


def test_parse_keyframe_arg() -> None:
    assert parse_keyframe_arg("photo.jpg@40").frame == 40
    assert parse_keyframe_arg("a@b/photo.jpg@2.5s").frame == 50
    k = parse_keyframe_arg("pose:kick")
    assert k.source == "pose:kick" and k.frame is None
    with pytest.raises(SpecError, match="POSE_OR_IMAGE@FRAME"):
        parse_keyframe_arg("photo.jpg@soon")
    with pytest.raises(SpecError, match="whole number"):
        parse_keyframe_arg("photo.jpg@4.5")


def test_load_pose_files(tmp_path: Path) -> None:
    pose = library_pose("t-pose")
    np.save(tmp_path / "p.npy", pose)
    (tmp_path / "p.json").write_text(json.dumps({"pose": pose.tolist()}))
    (tmp_path / "bare.json").write_text(json.dumps(pose.tolist()))
    for name in ("p.npy", "p.json", "bare.json"):
        np.testing.assert_allclose(load_pose(tmp_path / name), pose, atol=1e-6)
    # A pelvis-centred pose is stood on the floor; other bone lengths are rescaled.
    centred = pose - pose[0]
    np.save(tmp_path / "c.npy", centred * 1.1)
    out = load_pose(tmp_path / "c.npy")
    np.testing.assert_allclose(g.bone_lengths(out), g.target_bone_lengths(), atol=1e-5)
    assert 0.0 <= out[:, 1].min() < 0.01
    with pytest.raises(MissingResourceError, match=r"missing\.npy"):
        load_pose(tmp_path / "missing.npy")
    np.save(tmp_path / "mm.npy", pose * 1000)
    with pytest.raises(SpecError, match="millimetres"):
        load_pose(tmp_path / "mm.npy")
    np.save(tmp_path / "shape.npy", np.zeros((21, 3)))
    with pytest.raises(ShapeError, match=r"expected shape \(22, 3\)"):
        load_pose(tmp_path / "shape.npy")
    with pytest.raises(SpecError, match="no library pose"):
        load_pose("pose:moonwalk")


def test_library_poses_have_the_skeleton_and_stand_on_the_floor() -> None:
    for name in names():
        p = library_pose(name)
        np.testing.assert_allclose(g.bone_lengths(p), g.target_bone_lengths(), atol=1e-5)
        assert p[:, 1].min() == pytest.approx(0.0, abs=0.002)
        assert abs(g.facing_yaw(p.astype(np.float64))) < 0.05


@pytest.mark.parametrize(
    ("name", "words"),
    [
        ("arms-up", "both arms raised above the head"),
        ("t-pose", "arms stretched out to the sides"),
        ("kick-left", "kick forward with the left leg"),
        ("kick-right", "kick forward with the right leg"),
        ("side-kick-right", "right leg kicked out to the side"),
        ("lunge-left", "lunge with the left leg forward"),
        ("squat", "squatting"),
        ("knee-raise-right", "right knee raised"),
        ("bow", "bending forward"),
        ("stand", "standing upright"),
    ],
)
def test_captions_describe_the_geometry(name: str, words: str) -> None:
    assert words in describe_pose(library_pose(name))


def test_captions_swap_sides_for_the_mirrored_pose_and_ignore_facing() -> None:
    kick = library_pose("kick-left")
    assert "left leg" in describe_pose(kick)
    assert "right leg" in describe_pose(g.mirror_pose(kick))
    assert describe_pose(g.set_facing(kick.astype(np.float64), 2.0)) == describe_pose(kick)


def _landmarks_from_pose(pose: np.ndarray) -> np.ndarray:
    """Synthetic MediaPipe landmarks (HumanML3D axes) of a HumanML3D pose: hips wider, a head."""
    L = np.zeros((33, 3))
    for name in ("shoulder", "elbow", "wrist", "knee", "ankle"):
        for side in ("left", "right"):
            L[E.MP[f"{side}_{name}"]] = pose[J[f"{side}_{name}"]]
    for side in ("left", "right"):
        L[E.MP[f"{side}_hip"]] = pose[J[f"{side}_hip"]]
        L[E.MP[f"{side}_foot_index"]] = pose[J[f"{side}_foot"]]
        L[E.MP[f"{side}_heel"]] = pose[J[f"{side}_ankle"]] - [0, 0.05, 0.05]
    L[E.MP["left_ear"]] = pose[J["head"]] + [0.07, 0, 0]
    L[E.MP["right_ear"]] = pose[J["head"]] - [0.07, 0, 0]
    L[E.MP["nose"]] = pose[J["head"]] + [0, 0, 0.1]
    return L


def test_landmark_mapping_keeps_limb_directions_and_skeleton() -> None:
    pose = library_pose("kick-right").astype(np.float64)
    L = _landmarks_from_pose(pose)
    out, guessed = E.landmarks_to_joints(L)
    assert guessed == []
    np.testing.assert_allclose(g.bone_lengths(out), g.target_bone_lengths(), atol=1e-6)
    d_in, d_out = g.bone_directions(pose), g.bone_directions(out)
    for limb in ("knee", "ankle", "foot", "elbow", "wrist"):
        for side in ("left", "right"):
            j = J[f"{side}_{limb}"]
            assert d_in[j] @ d_out[j] > 0.9999, (side, limb)
    # Trunk bones follow the trunk: the rebuilt spine points where the original does.
    assert g.normalize(out[J["neck"]] - out[0]) @ g.normalize(pose[J["neck"]] - pose[0]) > 0.99


def test_landmark_mapping_reports_unseen_joints() -> None:
    L = _landmarks_from_pose(library_pose("stand").astype(np.float64))
    visible = np.ones(33, bool)
    for name in ("left_knee", "left_ankle", "left_foot_index"):
        visible[E.MP[name]] = False
    _, guessed = E.landmarks_to_joints(L, visible)
    assert set(guessed) == {"left_knee", "left_ankle", "left_foot"}


@pytest.mark.parametrize(("roll", "pitch"), [(15, 0), (-20, 0), (0, 15), (10, -12), (25, 10)])
def test_upright_removes_camera_roll_and_pitch(roll: float, pitch: float) -> None:
    for name in ("stand", "kick-right", "arms-up"):
        pose = library_pose(name).astype(np.float64)
        tilt = Rotation.from_euler("zx", [roll, pitch], degrees=True).as_matrix()
        tilted = g.rotate_about_pelvis(pose, tilt)
        fixed, _, note = E.upright(tilted, feet_visible=True)
        assert note is None
        ref, _, _ = E.upright(pose, feet_visible=True)  # the balance "up" of the untilted pose
        err = np.linalg.norm(E.finish_pose(fixed) - E.finish_pose(ref), axis=1).max()
        assert err < 0.05, (name, roll, pitch, err)


def test_upright_keeps_the_camera_vertical_without_feet_or_balance() -> None:
    pose = library_pose("stand").astype(np.float64)
    _, angle, note = E.upright(pose, feet_visible=False)
    assert angle == 0 and "level camera" in note
    lying = g.rotate_about_pelvis(pose, Rotation.from_euler("x", 80, degrees=True).as_matrix())
    out, angle, note = E.upright(lying, feet_visible=True)
    assert angle == 0 and "balanced" in note
    np.testing.assert_allclose(out, lying)


def test_place_frames_keeps_order_and_spacing() -> None:
    a, b, c = library_pose("arms-up"), library_pose("squat"), library_pose("kick-right")
    frames = place_frames([a, b, c], [None, 80, None], length=196)
    assert frames[1] == 80 and frames[0] < 80 < frames[2]
    assert 80 - frames[0] >= frames_needed(a, b) and frames[2] - 80 >= frames_needed(b, c)
    even = place_frames([a, b, c], [None, None, None], length=196)
    assert even == sorted(even) and even[0] > 0 and even[-1] < 195
    with pytest.raises(SpecError, match="need at least"):
        place_frames([a, b, c], [None, None, None], length=30)
    with pytest.raises(SpecError, match="time order"):
        place_frames([a, b], [100, 50], length=196)


def test_orient_pose_faces_along_the_path() -> None:
    path = parse_inline("circle:radius=2", frames=196)
    pose = library_pose("arms-up")
    out, _ = orient_pose(pose, 49, path.points, path.mask, path.heading)
    travel = path.points[50, [0, 2]] - path.points[48, [0, 2]]
    facing = g.facing_yaw(out.astype(np.float64))
    assert abs(np.angle(np.exp(1j * (facing - np.arctan2(travel[0], travel[1]))))) < 0.05
    np.testing.assert_allclose(out[0, [0, 2]], path.points[49, [0, 2]], atol=1e-5)
    np.testing.assert_allclose(out[:, 1], pose[:, 1], atol=1e-5)  # heights untouched


# --- against the real HumanML3D motion (shared reference folder) ------------------------------


@pytest.fixture(scope="module")
def real_motion(shared: Path) -> np.ndarray:
    path = shared / "reference" / "humanml3d" / "new_joints" / "012314.npy"
    if not path.is_file():
        pytest.skip(f"needs {path}")
    return np.load(path).astype(np.float64)


def test_rigid_bone_directions_match_real_data(real_motion: np.ndarray) -> None:
    Jm = real_motion
    up = (Jm[:, 16] + Jm[:, 17]) / 2 - Jm[:, 0]
    errs = []
    for name, (parent_lat, chain) in {
        "left_hip": ((1, 2), (0, 1)), "right_hip": ((1, 2), (0, 2)), "spine1": ((1, 2), (0, 3)),
        "neck": ((16, 17), (9, 12)), "left_collar": ((16, 17), (9, 13)), "head": ((16, 17), (12, 15)),
    }.items():  # fmt: skip
        a, b = chain
        local = []
        for t in range(len(Jm)):
            F = g.frame_from(Jm[t, parent_lat[0]] - Jm[t, parent_lat[1]], up[t])
            local.append(F.T @ g.normalize(Jm[t, b] - Jm[t, a]))
        median = g.normalize(np.median(np.array(local), axis=0))
        errs.append(np.degrees(np.arccos(np.clip(median @ g.normalize(np.array(g.RIGID_DIRECTIONS[name])), -1, 1))))
    assert max(errs) < 6.0, errs


def test_standing_pelvis_height_matches_the_dataset(shared: Path) -> None:
    mean = shared / "reference" / "humanml3d" / "Mean.npy"
    if not mean.is_file():
        pytest.skip(f"needs {mean}")
    assert g.standing_pelvis_height() == pytest.approx(float(np.load(mean)[3]), abs=0.03)
