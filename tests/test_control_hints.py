"""Feature hints: the controls written as the features they decide (ikmo/control_hints.py),
checked against real motions through the independent recovery (Rust ``recover_joints``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from ikmo import kinematics
from ikmo.control import Controls
from ikmo.control_hints import _turn, feature_hints, hint_dim, hint_heading, pose_facing
from ikmo.kinematics import torch_twin
from ikmo.skeleton import HUMANML3D
from tests.kin_fixtures import random_motion


def _real(seed: int, frames: int = 81):
    """Features of a synthetic walk (the converter's own processing) and their joints."""
    rng = np.random.default_rng(seed)
    feats = kinematics.features_from_joints(random_motion(rng, frames, walk=2.0, skeleton=HUMANML3D), skeleton=HUMANML3D)
    f = torch.from_numpy(feats)[None]
    return f, torch.from_numpy(kinematics.recover_joints(feats))[None]


def _stats(f: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    return f[0].mean(0), f[0].std(0) + 0.01


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_root_hint_walks_the_given_path_exactly(seed: int) -> None:
    f, joints = _real(seed)
    t = f.shape[1]
    mean, std = _stats(f)
    every = torch.ones(1, t, dtype=torch.bool)
    controls = Controls(joints[:, :, 0], every, torch.zeros_like(joints), torch.zeros(1, t, dtype=torch.bool))
    hint = feature_hints(controls, HUMANML3D, mean, std)
    assert hint.shape == (1, t, hint_dim(22))
    walked = f.clone()
    walked[..., :4] = hint[..., :4] * std[:4] + mean[:4]
    pelvis = kinematics.recover_joints(walked[0].numpy())[:, 0]  # Rust, not the twin the hint mirrors
    assert np.abs(pelvis - joints[0, :, 0].numpy()).max() < 1e-4


def test_the_pose_hint_is_the_ric_of_the_keyframes_and_the_heading_meets_their_facing() -> None:
    f, joints = _real(3)
    t = f.shape[1]
    mean, std = _stats(f)
    keys = torch.zeros(1, t, dtype=torch.bool)
    keys[0, [0, 20, 45, 70]] = True
    controls = Controls(joints[:, :, 0], torch.ones(1, t, dtype=torch.bool), joints * keys[..., None, None], keys)
    hint = feature_hints(controls, HUMANML3D, mean, std)
    ric = hint[..., 4:67] * std[4:67] + mean[4:67]
    # The features' heading is the smoothed facing, the hint's the pose's own facing: turned by
    # the difference of the two, the hint is the features' ric exactly (frame 0: no turn at all).
    real = f[..., 4:67].reshape(1, t, 21, 3)
    mine = ric.reshape(1, t, 21, 3)
    half_gap = (torch_twin.root_angle(f) + pose_facing(joints, HUMANML3D) / 2)[..., None]
    x, z = _turn(mine[..., 0], mine[..., 2], half_gap)
    turned = torch.stack([x, mine[..., 1], z], dim=-1)
    assert float((turned - real)[keys].abs().max()) < 1e-4
    assert float((mine - real)[0, 0].abs().max()) < 1e-5
    assert float(hint[..., 4:67][~keys].abs().max()) == 0.0
    # Integrating the hint's rotation velocity turns the body to each keyframe's facing.
    walked = f.clone()
    walked[..., :4] = hint[..., :4] * std[:4] + mean[:4]
    angle = torch_twin.root_angle(walked)[0]
    facing = pose_facing(joints[0], HUMANML3D)
    off = torch.remainder(facing + 2 * angle + math.pi, 2 * math.pi) - math.pi
    assert float(off[[20, 45, 70]].abs().max()) < 1e-4


def test_the_heading_follows_a_turning_path_and_holds_when_still() -> None:
    t = 60
    s = torch.linspace(0, math.pi, t)
    circle = torch.stack([1.5 * (1 - torch.cos(s)), torch.full_like(s, 0.9), 1.5 * torch.sin(s)], dim=-1)[None]
    circle[:, 40:] = circle[:, 40:41]  # stops at frame 40
    every = torch.ones(1, t, dtype=torch.bool)
    controls = Controls(circle, every, torch.zeros(1, t, 22, 3), torch.zeros(1, t, dtype=torch.bool))
    heading = hint_heading(controls, circle, HUMANML3D)[0]
    travel = torch.atan2(*(circle[0, 1:] - circle[0, :-1])[:, [0, 2]].T)
    # The heading follows the smoothed direction of travel: turning all the way, at the
    # tangent's rate in the middle of the walk (the smoothing slows it near the ends).
    assert heading[0] == 0 and bool((torch.diff(heading[:40]) > 0).all())
    rate, true_rate = float(heading[25] - heading[15]) / 10, float(travel[25] - travel[15]) / 10
    assert rate == pytest.approx(true_rate, rel=0.2)
    assert torch.equal(heading[41:], heading[41:42].expand(t - 41))


def test_nothing_given_gives_a_zero_hint() -> None:
    t = 30
    controls = Controls.empty(2, t)
    hint = feature_hints(controls, HUMANML3D, torch.zeros(263), torch.ones(263))
    assert hint.shape == (2, t, hint_dim(22))
    assert float(hint.abs().max()) == 0.0


def test_the_flags_say_where_the_root_hint_lies_between_given_points_and_how_far_apart() -> None:
    """One point at frame 30 of 60 (20 fps): frames 0-30 lie between the start and it, 1.5 s
    apart (over SPAN_SECONDS); after it nothing brackets a frame (span 0). No path: nothing is inside."""
    from ikmo.control_hints import SPAN_SECONDS, hint_parts

    t = 60
    controls = Controls.empty(2, t)
    controls.traj_mask[0, 30] = True
    controls.traj[0, 30] = torch.tensor([1.0, 0.9, 2.0])
    parts = hint_parts(feature_hints(controls, HUMANML3D, torch.zeros(263), torch.ones(263)), 22)
    inside, span = parts["inside"][..., 0], parts["span"][..., 0]
    assert inside[0, :31].all() and not inside[0, 31:].any() and not inside[1].any()
    torch.testing.assert_close(span[0, :31], torch.full((31,), 1.5 / SPAN_SECONDS))
    assert float(span[0, 31:].abs().max()) == 0.0 and float(span[1].abs().max()) == 0.0
    # A second point at frame 40: frames 31-40 lie between points 0.5 s apart; frame 30 takes
    # the longer of its two sides.
    controls.traj_mask[0, 40] = True
    parts = hint_parts(feature_hints(controls, HUMANML3D, torch.zeros(263), torch.ones(263)), 22)
    span = parts["span"][0, :, 0]
    torch.testing.assert_close(span[31:41], torch.full((10,), 0.5 / SPAN_SECONDS))
    torch.testing.assert_close(span[30], torch.tensor(1.5 / SPAN_SECONDS))
    assert parts["inside"][0, :41, 0].all() and not parts["inside"][0, 41:, 0].any()


def test_the_spline_path_meets_the_points_without_the_linear_path_s_velocity_jumps() -> None:
    from ikmo.control import interpolate_path
    from ikmo.control_hints import spline_path

    t = 61
    s = torch.linspace(0, 2 * math.pi, t)
    curve = torch.stack([torch.sin(s), 0.9 + 0.05 * torch.sin(3 * s), 1.0 - torch.cos(s)], dim=-1)[None]
    given = torch.zeros(1, t, dtype=torch.bool)
    given[0, ::10] = True
    spline = spline_path(curve * given[..., None], given)
    linear, _ = interpolate_path(curve * given[..., None], given)
    torch.testing.assert_close(spline[given], curve[given])  # through every point
    torch.testing.assert_close(spline[..., 1], linear[..., 1])  # heights stay linear

    def kink(path: torch.Tensor) -> float:  # the largest change of velocity at an inner given frame
        v = torch.diff(path[0, :, [0, 2]], dim=0)
        return float(max((v[k] - v[k - 1]).norm() for k in range(10, 60, 10)))

    assert kink(spline) < 0.2 * kink(linear)
    assert float((spline - curve)[0, :, [0, 2]].norm(dim=-1).max()) < 0.7 * float((linear - curve)[0, :, [0, 2]].norm(dim=-1).max())
    # The root hint on it still reaches every given point (5 sparse ones, frame 0 not among them).
    f, joints = _real(6)
    tm = torch.zeros(1, f.shape[1], dtype=torch.bool)
    tm[0, [7, 25, 40, 61, 79]] = True
    controls = Controls(joints[:, :, 0] * tm[..., None], tm, torch.zeros_like(joints), torch.zeros_like(tm))
    mean, std = _stats(f)
    hint = feature_hints(controls, HUMANML3D, mean, std, path="spline")
    walked = f.clone()
    walked[..., :4] = hint[..., :4] * std[:4] + mean[:4]
    pelvis = kinematics.recover_joints(walked[0].numpy())[:, 0]
    assert np.abs(pelvis[tm[0].numpy()] - joints[0, tm[0], 0].numpy()).max() < 1e-4


def test_a_facing_target_turns_the_hint_in_the_second_before_it_and_keyframes_still_blend_linearly() -> None:
    """A walk straight along +Z asked to face +X (90 degrees) at frame 60: the hint's heading is
    the path's (0) until a second before, eases into the target (no jump in turning speed at
    either end), and holds it after. A keyframe's facing at the same frame is blended in over
    the whole gap, as the model was trained."""
    from ikmo.control_hints import FACING_TURN_SECONDS

    t, target = 100, 60
    walk = torch.zeros(1, t, 3)
    walk[..., 2] = torch.arange(t) * 0.06  # 1.2 m/s, faster than the turn speed
    mask = torch.ones(1, t, dtype=torch.bool)
    facing_mask = torch.zeros(1, t, dtype=torch.bool)
    facing_mask[0, target] = True
    controls = Controls(walk, mask, torch.zeros(1, t, 22, 3), torch.zeros(1, t, dtype=torch.bool),
                        facing=torch.full((1, t), math.pi / 2), facing_mask=facing_mask)
    heading = hint_heading(controls, walk, HUMANML3D)[0]
    ramp = int(FACING_TURN_SECONDS * HUMANML3D.fps)
    assert heading[: target - ramp + 1].abs().max() < 1e-6  # walking ahead until the turn
    assert heading[target:].sub(math.pi / 2).abs().max() < 1e-6  # met, then held
    turning = heading[target - ramp : target + 1].diff()
    assert (turning >= 0).all() and turning[0] < turning.max() / 4 and turning[-1] < turning.max() / 4
    # A keyframe pose turned the same way is blended in over the whole gap from frame 0.
    from ikmo.agents.geometry import neutral_pose, rot_y

    pose = torch.from_numpy(neutral_pose() @ rot_y(math.pi / 2).T).float()
    poses = torch.zeros(1, t, 22, 3)
    poses[0, target] = pose
    keyed = hint_heading(Controls(walk, mask, poses, facing_mask.clone()), walk, HUMANML3D)[0]
    own = float(pose_facing(pose, HUMANML3D))
    assert abs(keyed[target] - own) < 1e-5 and abs(own) > 1.0
    assert abs(keyed[target // 2] - own / 2) < 1e-5  # linear: half way at half the gap
