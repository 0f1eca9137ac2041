"""MotionSpec: schema, round trip, validation messages, dense controls."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from ikmo.agents.geometry import neutral_pose
from ikmo.agents.poses import library_pose
from ikmo.errors import MissingResourceError, SpecError
from ikmo.skeleton import HUMANML3D
from ikmo.spec import MotionSpec


def _spec(**kw: object) -> dict:
    base = {
        "prompt": "a person walks in a circle",
        "length": 196,
        "keyframes": [{"frame": 40, "pose": neutral_pose().tolist()}],
        "trajectory": {"kind": "segments", "segments": [{"type": "circle", "radius": 2}]},
    }
    base.update(kw)
    return base


def test_round_trip_and_schema(tmp_path: Path) -> None:
    spec = MotionSpec.from_data(_spec())
    path = spec.save(tmp_path / "spec.json")
    again = MotionSpec.load(path)
    assert again == spec
    # An independent validator accepts what we write under the schema we publish.
    jsonschema.validate(json.loads(path.read_text()), MotionSpec.json_schema())
    assert not list(tmp_path.glob(".spec.json*"))  # atomic write left nothing behind


def test_schema_rejects_what_validation_rejects_structurally() -> None:
    bad = _spec(length="long")
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, MotionSpec.json_schema())
    with pytest.raises(SpecError, match="length"):
        MotionSpec.from_data(bad)


def test_to_controls_shapes_and_values() -> None:
    spec = MotionSpec.from_data(_spec())
    c = spec.to_controls()
    assert c.batch == 1 and c.frames == 196
    traj, traj_mask, poses, pose_mask = (x[0].numpy() for x in (c.traj, c.traj_mask, c.poses, c.pose_mask))
    assert traj.shape == (196, 3) and traj.dtype == np.float32
    assert traj_mask.shape == (196,) and traj_mask.dtype == bool and traj_mask.all()
    assert poses.shape == (196, 22, 3) and poses.dtype == np.float32
    assert pose_mask.sum() == 1 and pose_mask[40]
    np.testing.assert_allclose(poses[40], neutral_pose(), atol=1e-6)
    assert c.pose_targets[0, 40].all() and not c.pose_targets[0, 39].any()
    # The pelvis height follows the keyframe at its frame.
    assert traj[40, 1] == pytest.approx(neutral_pose()[0, 1], abs=1e-4)


def test_guessed_joints_are_not_targets() -> None:
    kf = {"frame": 40, "pose": neutral_pose().tolist(), "guessed_joints": ["left_wrist", "right_ankle"]}
    c = MotionSpec.from_data(_spec(keyframes=[kf])).to_controls()
    names = list(HUMANML3D.joint_names)
    left_out = {names.index("left_wrist"), names.index("right_ankle")}
    assert [j for j in range(22) if not c.pose_targets[0, 40, j]] == sorted(left_out)
    # An explicit joint_mask combines with the guesses; the pelvis is always a target.
    kf["joint_mask"] = [j != names.index("head") and j != 0 for j in range(22)]
    c = MotionSpec.from_data(_spec(keyframes=[kf])).to_controls()
    assert not c.pose_targets[0, 40, names.index("head")] and c.pose_targets[0, 40, 0]
    assert int((~c.pose_targets[0, 40]).sum()) == 3


def test_dense_trajectory_with_gaps() -> None:
    pts = [None] * 196
    for t in range(0, 196, 10):
        pts[t] = [0.0, 0.95, t * 0.05]
    spec = MotionSpec.from_data(_spec(trajectory={"kind": "dense", "points": pts}, keyframes=[]))
    c = spec.to_controls()
    assert int(c.traj_mask.sum()) == 20 and float(c.traj[0, 10, 2]) == pytest.approx(0.5)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"keyframes": [{"frame": 300, "pose": neutral_pose().tolist()}]}, r"frame 300 is outside the motion, which has 196 frames"),
        ({"length": 1500}, "less than or equal to 1200"),
        ({"prompt": "   "}, "prompt is empty"),
        ({"keyframes": [{"frame": 5, "pose": (neutral_pose() * 1000).tolist()}]}, "millimetres"),
        ({"keyframes": [{"frame": 5, "pose": (neutral_pose() - [0, 0.96, 0]).tolist()}]}, "below the floor"),
        ({"keyframes": [{"frame": 5, "pose": neutral_pose()[:21].tolist()}]}, "at least 22"),
        ({"trajectory": {"kind": "segments", "segments": [{"type": "line", "length": 60, "speed": 15}]}}, "faster than a person can run"),
        ({"trajectory": {"kind": "dense", "points": [[0, 0.95, 0]] * 10}}, "10 entries but the motion has 196 frames"),
        ({"trajectory": {"kind": "segments", "segments": [{"type": "circle", "radius": 2}], "height": 950}}, "pelvis height"),
    ],
)
def test_validation_messages_say_what_to_change(change: dict, message: str) -> None:
    with pytest.raises(SpecError, match=message):
        MotionSpec.from_data(_spec(**change))


def test_nan_is_rejected_with_the_joint_named() -> None:
    pose = neutral_pose().tolist()
    pose[20][1] = float("nan")
    with pytest.raises(SpecError, match="left_wrist"):
        MotionSpec.from_data(_spec(keyframes=[{"frame": 5, "pose": pose}]))


def test_keyframes_closer_than_the_pose_change_allows() -> None:
    a, b = neutral_pose(), library_pose("arms-up")
    kfs = [{"frame": 40, "pose": a.tolist()}, {"frame": 42, "pose": b.tolist()}]
    with pytest.raises(SpecError, match=r"0\.10 s apart.*put them at least \d+ frames apart"):
        MotionSpec.from_data(_spec(keyframes=kfs))
    kfs[1]["frame"] = 60
    MotionSpec.from_data(_spec(keyframes=kfs))


def test_turning_on_the_spot_is_not_a_limb_movement() -> None:
    from ikmo.agents.geometry import set_facing

    a = neutral_pose()
    b = set_facing(a, np.pi / 2)
    MotionSpec.from_data(_spec(keyframes=[{"frame": 40, "pose": a.tolist()}, {"frame": 44, "pose": b.tolist()}], trajectory=None))


def test_height_mismatch_with_a_dense_trajectory() -> None:
    squat = library_pose("squat")
    pts = [[0.0, 0.95, 0.0]] * 196
    with pytest.raises(SpecError, match="trajectory puts the pelvis"):
        MotionSpec.from_data(_spec(keyframes=[{"frame": 50, "pose": squat.tolist()}], trajectory={"kind": "dense", "points": pts}))


def test_warnings_for_fast_paths_and_guessed_joints() -> None:
    spec = MotionSpec.from_data(
        _spec(
            trajectory={"kind": "segments", "segments": [{"type": "line", "length": 8, "speed": 5}]},
            keyframes=[{"frame": 40, "pose": neutral_pose().tolist(), "guessed_joints": ["left_foot"]}],
        )
    )
    text = " ".join(spec.warnings())
    assert "faster than nearly all training motions" in text and "left_foot" in text


def test_load_errors_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(MissingResourceError, match=r"nope\.json"):
        MotionSpec.load(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{ not json")
    with pytest.raises(SpecError, match=r"bad\.json: not valid JSON \(line 1"):
        MotionSpec.load(bad)


def test_ground_trajectory_takes_its_height_from_the_skeleton_and_keyframes() -> None:
    from ikmo.agents.geometry import standing_pelvis_height
    from ikmo.agents.poses import library_pose

    squat = library_pose("squat")
    points = [None if t % 5 else [0.02 * t, 0.01 * t] for t in range(80)]
    spec = MotionSpec.from_data({
        "prompt": "walk, then squat", "length": 80, "trajectory": {"kind": "ground", "points": points},
        "keyframes": [{"frame": 70, "pose": (squat - squat[:1] + [0.02 * 70, squat[0, 1], 0.7]).tolist()}],
    })
    pts, mask, _ = spec.trajectory_arrays()
    assert mask.sum() == 16 and not mask[1]
    assert np.allclose(pts[mask][:, [0, 2]], np.array([p for p in points if p is not None]), atol=1e-6)
    assert pts[0, 1] == pytest.approx(standing_pelvis_height(), abs=1e-6)  # far from the keyframe: standing
    assert pts[70, 1] == pytest.approx(float(squat[0, 1]), abs=1e-5)  # at the squat: its pelvis height
    jsonschema.validate(json.loads(spec.to_json()), MotionSpec.json_schema())
    with pytest.raises(SpecError, match="80 frames"):
        MotionSpec.from_data({"prompt": "walk", "length": 80, "trajectory": {"kind": "ground", "points": points[:50]}})
    with pytest.raises(SpecError, match="NaN"):
        MotionSpec.from_data({"prompt": "walk", "length": 80, "trajectory": {"kind": "ground", "points": [[float("nan"), 0.0]] * 80}})


def test_a_pose_in_another_joint_order_is_refused_but_another_rigs_proportions_are_not() -> None:
    pose = neutral_pose()
    shuffled = pose[np.r_[0, 2, 1, 3, 5, 4, 6, 8, 7, 9, 11, 10, 12, 14, 13, 15, 17, 16, 21, 20, 19, 18]]  # elbows and wrists crossed
    with pytest.raises(SpecError, match="is the joint order HumanML3D's"):
        MotionSpec.from_data(_spec(keyframes=[{"frame": 40, "pose": shuffled.tolist()}]))
    # A Bandai take's shoulder bones are 40 % of HumanML3D's and its neck half: a real rig, accepted.
    rig = pose.copy()
    names = list(HUMANML3D.joint_names)
    parents = np.asarray(HUMANML3D.parents)
    for name, scale in (("left_shoulder", 0.4), ("right_shoulder", 0.4), ("neck", 0.5)):
        j = names.index(name)
        below = [j] + [k for k in range(22) if j in _ancestors(k, parents)]
        rig[below] -= (1 - scale) * (pose[j] - pose[parents[j]])
    MotionSpec.from_data(_spec(keyframes=[{"frame": 40, "pose": rig.tolist()}]))


def _ancestors(k: int, parents: np.ndarray) -> set[int]:
    out = set()
    while parents[k] >= 0:
        k = int(parents[k])
        out.add(k)
    return out
