"""Realism and in-betweening metrics (ikmo.eval.realism) on motions whose answer is known by
construction: rigid and stretched skeletons, feet shifted off the floor, polynomial paths,
sinusoidal limbs whose linear interpolation error has a closed form."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ikmo.errors import NonFiniteError, ShapeError, TooShortError
from ikmo.eval import realism
from ikmo.skeleton import HUMANML3D, KIT, Skeleton

REAL_MOTION = Path("reference/humanml3d/new_joints/012314.npy")


def rest_pose(skeleton: Skeleton, bone: float = 0.15) -> np.ndarray:
    """A pose ``[J, 3]`` in metres from the skeleton's bone directions (every bone ``bone`` long)."""
    pos = np.zeros((skeleton.n_joints, 3))
    for child, parent in enumerate(skeleton.parents):
        if parent >= 0:
            pos[child] = pos[parent] + bone * np.asarray(skeleton.raw_offsets[child], dtype=np.float64)
    return pos


def rigid_motion(skeleton: Skeleton, frames: int = 60) -> np.ndarray:
    """The rest pose turning about y and walking along x: rigid, so every bone keeps its length."""
    pose = rest_pose(skeleton)
    t = np.arange(frames)
    angle = 0.05 * t
    c, s = np.cos(angle), np.sin(angle)
    rot = np.zeros((frames, 3, 3))
    rot[:, 0, 0], rot[:, 0, 2], rot[:, 1, 1], rot[:, 2, 0], rot[:, 2, 2] = c, s, 1, -s, c
    return np.einsum("tij,kj->tki", rot, pose) + np.stack([0.03 * t, 0 * t, 0 * t], -1)[:, None]


def feet_on_floor(joints: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    """``joints`` with each frame moved vertically so its lowest foot joint is at y = 0."""
    feet = list(skeleton.feet_left) + list(skeleton.feet_right)
    out = np.array(joints, dtype=np.float64)
    out[..., 1] -= out[:, feet, 1].min(axis=1)[:, None]
    return out


def stepping_motion(skeleton: Skeleton) -> tuple[np.ndarray, int]:
    """40 frames (metres) of a rigid pose standing with its lowest foot on the floor, sliding
    fast (2 m/s) in frames 10–14 and jumping 0.3 m (flight, 25–29). Returns the joints and how
    many of the 39 judged frames are slow, i.e. planted."""
    pose = feet_on_floor(rest_pose(skeleton)[None], skeleton)[0]
    frames = 40
    offset = np.zeros((frames, 3))
    step = np.zeros(frames)
    step[10:15] = 0.1  # 0.1 m/frame at 20 fps: 2 m/s
    step[25:30] = 0.1
    offset[:, 0] = np.cumsum(step)
    offset[25:30, 1] = 0.3
    # speed from frame t to t+1 is fast for t in 9..13 (slide) and 24..29 (jump and landing)
    return pose[None] + offset[:, None], 39 - 5 - 6


# --- bones --------------------------------------------------------------------------------------


def test_bone_cv_is_zero_for_a_rigid_synthetic_skeleton() -> None:
    cv = realism.bone_length_cv(rigid_motion(HUMANML3D), HUMANML3D)
    assert cv.per_bone.shape == (HUMANML3D.n_joints - 1,)
    assert cv.mean < 1e-12
    assert np.all(cv.per_bone < 1e-12)


def test_bone_cv_is_zero_for_a_real_motion(shared: Path) -> None:
    path = shared / REAL_MOTION
    if not path.is_file():
        pytest.skip(f"needs {path}")
    cv = realism.bone_length_cv(np.load(path), HUMANML3D)
    assert cv.per_bone.shape == (21,)
    assert cv.mean < 1e-5  # rigid by construction, up to float32 rounding


def test_stretched_bones_give_the_stretch_cv() -> None:
    joints = rigid_motion(HUMANML3D)
    scale = 1 + 0.1 * np.sin(0.3 * np.arange(len(joints)))
    root = joints[:, :1]
    stretched = root + (joints - root) * scale[:, None, None]  # every bone scaled by scale(t)
    cv = realism.bone_length_cv(stretched, HUMANML3D)
    want = scale.std() / scale.mean()
    assert want > 0.05
    np.testing.assert_allclose(cv.per_bone, want, rtol=1e-10)
    # only one bone stretched: only that entry moves
    one = joints.copy()
    one[:, 4:5] += 0.05 * np.sin(0.3 * np.arange(len(joints)))[:, None, None] * np.array([0, 1.0, 0])
    cv1 = realism.bone_length_cv(one, HUMANML3D)
    bones = HUMANML3D.bones
    touched = [i for i, (p, c) in enumerate(bones) if 4 in (p, c)]
    assert all(cv1.per_bone[i] > 1e-3 for i in touched)
    assert all(cv1.per_bone[i] < 1e-12 for i in range(len(bones)) if i not in touched)


# --- feet ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("skeleton", [HUMANML3D, KIT], ids=["humanml3d", "kit"])
def test_feet_shifted_down_penetrate_and_lifted_float(skeleton: Skeleton) -> None:
    metres, planted = stepping_motion(skeleton)
    unit = skeleton.units_per_metre  # KIT goes in as millimetres, comes out in metres
    base = realism.foot_contact_height(metres * unit, skeleton)
    assert base == (0.0, 0.0, planted / 39)
    down = metres - np.array([0, 0.05, 0])
    up = metres + np.array([0, 0.05, 0])
    pen = realism.foot_contact_height(down * unit, skeleton)
    flo = realism.foot_contact_height(up * unit, skeleton)
    assert pen.penetration == pytest.approx(0.05, abs=1e-6)
    assert pen.floating == 0.0
    assert flo.floating == pytest.approx(0.05, abs=1e-6)
    assert flo.penetration == 0.0
    assert pen.contact_fraction == flo.contact_fraction == planted / 39


def test_foot_contact_judges_only_slow_frames() -> None:
    metres, _ = stepping_motion(HUMANML3D)
    # the jump's 0.3 m is not float (fast frames); a slow hover is
    hover = metres.copy()
    hover[30:, :, 1] += 0.2
    got = realism.foot_contact_height(hover, HUMANML3D)
    slow_after_30 = 9  # frames 30..38 are slow, judged against frame t+1
    assert got.floating == pytest.approx(0.2 * slow_after_30 / 28, abs=1e-12)
    # over 2 m/s the slide (9..13, on the floor) and the airborne part of the jump (25..28,
    # 0.3 m up) count as contact too
    loose = realism.foot_contact_height(metres, HUMANML3D, contact_speed=2.5)
    assert loose.contact_fraction == (28 + 5 + 4) / 39
    assert loose.floating == pytest.approx(0.3 * 4 / 37, abs=1e-12)


def test_real_motion_shifted_off_the_floor(shared: Path) -> None:
    path = shared / REAL_MOTION
    if not path.is_file():
        pytest.skip(f"needs {path}")
    grounded = feet_on_floor(np.load(path), HUMANML3D)
    base = realism.foot_contact_height(grounded, HUMANML3D)
    assert base.penetration == base.floating == 0.0
    assert 0.3 < base.contact_fraction < 1.0
    pen = realism.foot_contact_height(grounded - np.array([0, 0.05, 0]), HUMANML3D)
    flo = realism.foot_contact_height(grounded + np.array([0, 0.05, 0]), HUMANML3D)
    assert (pen.penetration, pen.floating) == (pytest.approx(0.05, abs=1e-6), 0.0)
    assert (flo.floating, flo.penetration) == (pytest.approx(0.05, abs=1e-6), 0.0)


@pytest.mark.parametrize("skeleton", [HUMANML3D, KIT], ids=["humanml3d", "kit"])
def test_feet_below_floor_counts_every_phase(skeleton: Skeleton) -> None:
    """The sliding frames (10–14) are fast, so foot contact does not judge them; a toe through
    the floor there is counted all the same."""
    metres, _ = stepping_motion(skeleton)
    unit = skeleton.units_per_metre
    assert realism.feet_below_floor(metres * unit, skeleton) == 0.0
    toe = skeleton.feet_left[-1]
    dipped = metres.copy()
    dipped[10:14, toe, 1] = -0.03  # four of 40 frames, 3 cm down
    assert realism.foot_contact_height(dipped * unit, skeleton).penetration == 0.0  # planted frames only
    dipped[20, toe, 1] = -0.005  # under the 1 cm a viewer cannot see
    assert realism.feet_below_floor(dipped * unit, skeleton) == pytest.approx(4 / 40)
    assert realism.feet_below_floor(dipped * unit, skeleton, depth=0.0) == pytest.approx(5 / 40)
    both = np.stack([dipped, metres]) * unit
    assert realism.feet_below_floor(both, skeleton, lengths=[12, 40]) == pytest.approx(2 / 52)  # pooled, padding ignored
    with pytest.raises(ShapeError, match="depth"):
        realism.feet_below_floor(metres, skeleton, depth=-0.01)


def test_real_motion_has_no_feet_below_floor(shared: Path) -> None:
    path = shared / REAL_MOTION
    if not path.is_file():
        pytest.skip(f"needs {path}")
    grounded = feet_on_floor(np.load(path), HUMANML3D)
    assert realism.feet_below_floor(grounded, HUMANML3D) == 0.0
    assert realism.feet_below_floor(grounded - np.array([0, 0.02, 0]), HUMANML3D) > 0.3  # sunk 2 cm: planted frames through


# --- jerk ---------------------------------------------------------------------------------------


def test_constant_velocity_has_zero_jerk() -> None:
    pose = np.round(rest_pose(HUMANML3D) * 64) / 64  # dyadic: the differences are exact
    t = np.arange(30)[:, None, None]
    joints = pose + t * np.array([0.125, 0.0, -0.25])
    assert realism.jerk(joints, HUMANML3D) == 0.0
    assert realism.jerk(joints, HUMANML3D, per_second=True) == 0.0


@pytest.mark.parametrize("skeleton", [HUMANML3D, KIT], ids=["humanml3d", "kit"])
def test_cubic_motion_has_the_known_third_difference(skeleton: Skeleton) -> None:
    unit = skeleton.units_per_metre
    direction = np.array([2.0, -1.0, 2.0]) / 3
    t = np.arange(25, dtype=np.float64)[:, None, None]
    metres = rest_pose(skeleton) + (0.002 * t**3 - 0.01 * t**2 + 0.1 * t) * direction
    assert realism.jerk(metres * unit, skeleton) == pytest.approx(6 * 0.002, rel=1e-9)
    assert realism.jerk(metres * unit, skeleton, per_second=True) == pytest.approx(6 * 0.002 * skeleton.fps**3, rel=1e-9)


def test_jerk_ignores_padding() -> None:
    t = np.arange(20, dtype=np.float64)[:, None, None]
    joints = rest_pose(HUMANML3D) + 0.001 * t**3 * np.array([1.0, 0, 0])
    batch = np.zeros((2, 30, 22, 3))
    batch[0, :20] = joints
    batch[1, :12] = joints[:12]
    batch[:, 20:] = 50.0  # garbage past the lengths
    batch[1, 12:] = -7.0
    assert realism.jerk(batch, HUMANML3D, lengths=[20, 12]) == pytest.approx(0.006, rel=1e-9)
    with pytest.raises(TooShortError, match="4 frames"):
        realism.jerk(joints[:3], HUMANML3D)


def test_keyframe_jerk_sees_a_kink() -> None:
    k, slope = 15, 0.1
    t = np.arange(40, dtype=np.float64)[:, None, None]
    smooth = rest_pose(HUMANML3D) + 0.05 * t * np.array([1.0, 0, 0])
    kinked = smooth + slope * np.abs(t - k) * np.array([0, 0, 1.0])
    mask = np.zeros(40, bool)
    mask[k] = True
    assert realism.keyframe_jerk(smooth, mask, HUMANML3D) == pytest.approx(0.0, abs=1e-12)
    assert realism.keyframe_jerk(kinked, mask, HUMANML3D) == pytest.approx(2 * slope, rel=1e-9)
    # the whole-motion jerk dilutes the kink over 37 stencils
    assert realism.jerk(kinked, HUMANML3D) == pytest.approx(2 * 2 * slope / 37, rel=1e-9)
    first = np.zeros(40, bool)
    first[0] = True
    assert np.isnan(realism.keyframe_jerk(kinked, first, HUMANML3D))


# --- in-betweening ------------------------------------------------------------------------------


OMEGA = 2 * np.pi * 0.2 / 20  # 0.2 Hz at 20 fps, in radians per frame


def sinusoidal_motion(frames: int = 41) -> tuple[np.ndarray, np.ndarray]:
    """Rest pose + a linear walk + per-joint sinusoids (amplitude ≤ 0.1 m, ``OMEGA``). Returns the
    joints and their sinusoidal part alone (what linear interpolation gets wrong)."""
    rng = np.random.default_rng(3)
    t = np.arange(frames, dtype=np.float64)[:, None, None]
    amp = rng.uniform(0.02, 0.1, (1, 22, 3))
    phase = rng.uniform(0, 2 * np.pi, (1, 22, 3))
    wave = amp * np.sin(OMEGA * t + phase)
    return rest_pose(HUMANML3D) + 0.04 * t * np.array([1.0, 0, 0.5]) + wave, wave


def test_dense_keyframe_interpolation_is_nearly_exact() -> None:
    ref, wave = sinusoidal_motion()
    every2 = np.zeros(len(ref), bool)
    every2[::2] = True  # frames 0, 2, ..., 40: the last frame is a keyframe
    got = realism.interpolate_controls(ref, every2, every2, HUMANML3D)
    np.testing.assert_allclose(got[every2], ref[every2], atol=1e-12)
    # between two keyframes, linear interpolation of sin(ωt+φ) gives sin(ωt+φ)·cos ω
    odd = ~every2
    np.testing.assert_allclose(got[odd], ref[odd] - (1 - np.cos(OMEGA)) * wave[odd], atol=1e-12)
    err = realism.inbetween_errors(got, ref, every2, HUMANML3D)
    assert err.global_error < 2e-4
    assert err.pelvis_relative_error < 5e-4
    sparse = np.zeros(len(ref), bool)
    sparse[::10] = True
    coarse = realism.inbetween_errors(realism.interpolate_controls(ref, sparse, sparse, HUMANML3D), ref, sparse, HUMANML3D)
    assert coarse.global_error > 10 * err.global_error  # error grows with the gap squared


def test_interpolation_holds_the_ends_and_keeps_the_path_apart() -> None:
    ref, _ = sinusoidal_motion()
    traj = np.zeros(len(ref), bool)
    traj[[5, 30]] = True
    pose = np.zeros(len(ref), bool)
    pose[[10, 20]] = True
    got = realism.interpolate_controls(ref, traj, pose, HUMANML3D)
    np.testing.assert_allclose(got[:6, 0], np.broadcast_to(ref[5, 0], (6, 3)), atol=1e-12)
    np.testing.assert_allclose(got[30:, 0], np.broadcast_to(ref[30, 0], (11, 3)), atol=1e-12)
    np.testing.assert_allclose(got[17, 0], ref[5, 0] + (ref[30, 0] - ref[5, 0]) * 12 / 25, atol=1e-12)
    rel = got - got[:, :1]
    ref_rel = ref - ref[:, :1]
    np.testing.assert_allclose(rel[:11], np.broadcast_to(ref_rel[10], (11, 22, 3)), atol=1e-12)
    np.testing.assert_allclose(rel[15], (ref_rel[10] + ref_rel[20]) / 2, atol=1e-12)
    with pytest.raises(ShapeError, match="pose_mask"):
        realism.interpolate_controls(ref, traj, np.zeros(len(ref), bool), HUMANML3D)


def test_interpolation_of_a_padded_batch_matches_each_motion() -> None:
    ref, _ = sinusoidal_motion()
    mask = np.zeros((2, 41), bool)
    mask[:, ::3] = True
    batch = np.stack([ref, ref])
    batch[1, 25:] = 9.0
    got = realism.interpolate_controls(batch, mask, mask, HUMANML3D, lengths=[41, 25])
    np.testing.assert_allclose(got[0], realism.interpolate_controls(ref, mask[0], mask[0], HUMANML3D))
    np.testing.assert_allclose(got[1, :25], realism.interpolate_controls(ref[:25], mask[1, :25], mask[1, :25], HUMANML3D))
    np.testing.assert_allclose(got[1, 25:], np.broadcast_to(got[1, 24], (16, 22, 3)))


@pytest.mark.parametrize("skeleton", [HUMANML3D, KIT], ids=["humanml3d", "kit"])
def test_inbetween_errors_of_known_offsets(skeleton: Skeleton) -> None:
    unit = skeleton.units_per_metre
    ref = rigid_motion(skeleton, 30) * unit
    controlled = np.zeros(30, bool)
    controlled[[0, 9, 29]] = True
    assert realism.inbetween_errors(ref, ref, controlled, skeleton) == (0.0, 0.0)
    moved = ref + np.array([0.03, 0.0, 0.04]) * unit  # 5 cm everywhere, same pose
    moved[controlled] += 7.0 * unit  # controlled frames are not scored
    err = realism.inbetween_errors(moved, ref, controlled, skeleton)
    assert err.global_error == pytest.approx(0.05, rel=1e-9)
    assert err.pelvis_relative_error == pytest.approx(0.0, abs=1e-9)
    bent = ref.copy()
    bent[:, 3] += np.array([0.0, 0.1, 0.0]) * unit  # one non-root joint 10 cm off
    err = realism.inbetween_errors(bent, ref, controlled, skeleton)
    assert err.global_error == pytest.approx(0.1 / skeleton.n_joints, rel=1e-9)
    assert err.pelvis_relative_error == pytest.approx(0.1 / skeleton.n_joints, rel=1e-9)
    assert all(np.isnan(realism.inbetween_errors(ref, ref, np.ones(30, bool), skeleton)))


# --- paired comparison --------------------------------------------------------------------------


def test_identical_methods_differ_by_exactly_zero(rng: np.random.Generator) -> None:
    a = rng.normal(size=200)
    assert realism.paired_difference(a, a.copy()) == 0.0
    assert realism.paired_bootstrap(a, a.copy()) == (0.0, 0.0, 0.0)


def test_a_constant_shift_is_recovered_exactly(rng: np.random.Generator) -> None:
    b = rng.integers(-100, 100, size=128) / 8  # dyadic: b + 0.125 − b is exact
    assert realism.paired_difference(b + 0.125, b) == 0.125
    assert realism.paired_bootstrap(b + 0.125, b) == (0.125, 0.125, 0.125)


def test_bootstrap_interval_has_the_normal_width(rng: np.random.Generator) -> None:
    b = rng.normal(size=400) * 5  # big spread between motions, cancelled by pairing
    d = rng.normal(0.3, 1.0, size=400)
    mean, lo, hi = realism.paired_bootstrap(b + d, b, n=4000, seed=1)
    assert mean == pytest.approx(d.mean(), abs=1e-12)
    assert lo < mean < hi
    assert hi - lo == pytest.approx(2 * 1.96 * d.std() / np.sqrt(d.size), rel=0.1)
    assert realism.paired_bootstrap(b + d, b, n=4000, seed=1) == (mean, lo, hi)


# --- bad input ----------------------------------------------------------------------------------


def test_bad_shapes_name_the_argument() -> None:
    joints = rigid_motion(HUMANML3D, 10)
    mask = np.zeros(10, bool)
    with pytest.raises(ShapeError, match="joints"):
        realism.jerk(joints[:, :21], HUMANML3D)
    with pytest.raises(ShapeError, match="joints"):
        realism.bone_length_cv(joints, KIT)
    with pytest.raises(ShapeError, match="joints"):
        realism.foot_contact_height(joints[..., :2], HUMANML3D)
    with pytest.raises(ShapeError, match="pose_mask"):
        realism.keyframe_jerk(joints, mask[:9], HUMANML3D)
    with pytest.raises(ShapeError, match="reference"):
        realism.inbetween_errors(joints, joints[:9], mask, HUMANML3D)
    with pytest.raises(ShapeError, match="controlled_mask"):
        realism.inbetween_errors(joints, joints, np.zeros((2, 10)), HUMANML3D)
    with pytest.raises(ShapeError, match="lengths"):
        realism.jerk(joints[None], HUMANML3D, lengths=[11])
    with pytest.raises(ShapeError, match="traj_mask"):
        realism.interpolate_controls(joints, mask[:5], mask, HUMANML3D)
    with pytest.raises(ShapeError, match="a:"):
        realism.paired_difference(np.zeros((2, 2)), np.zeros(4))
    with pytest.raises(ShapeError, match="b:"):
        realism.paired_bootstrap(np.zeros(4), np.zeros(5))
    bad = joints.copy()
    bad[3, 2, 1] = np.nan
    with pytest.raises(NonFiniteError, match="joints"):
        realism.jerk(bad, HUMANML3D)
    with pytest.raises(NonFiniteError, match="b:"):
        realism.paired_difference(np.zeros(3), np.array([0, np.nan, 0]))
