"""The rig fitter behind BVH, glTF and the Blender add-on: exact on rigid motions, bounded on noisy ones."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ikmo.errors import NonFiniteError, ShapeError
from ikmo.export.common import fit_motion, rig_skeleton
from ikmo.export.rig import bone_lengths, fit_rig, kabsch, matrix_to_quaternion, swing
from ikmo.motion_file import MotionFile
from ikmo.skeleton import HUMANML3D, KIT

TOL_M = 0.01  # the acceptance: within 1 cm on every frame


def smooth_noise(rng: np.random.Generator, shape: tuple[int, ...], sigma: float, width: int = 5) -> np.ndarray:
    """Temporally smooth per-joint noise, like the bone-length wobble of a generated motion."""
    n = rng.normal(size=shape)
    k = np.ones(width) / width
    n = np.apply_along_axis(lambda x: np.convolve(x, k, mode="same"), 0, n)
    return n / n.std() * sigma


def random_rigid_motion(rng: np.random.Generator, frames: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """Joints from forward kinematics of HumanML3D-like offsets under random rotations (independent of the fitter)."""
    parents = HUMANML3D.parents
    offsets = HUMANML3D.target_offsets.astype(np.float64) + rng.normal(0, 0.02, (22, 3))
    offsets[0] = 0
    rots = Rotation.random(frames * 22, random_state=rng.integers(1 << 31)).as_matrix().reshape(frames, 22, 3, 3)
    glob = np.empty_like(rots)
    pos = np.empty((frames, 22, 3))
    root = np.cumsum(rng.normal(0, 0.02, (frames, 3)), axis=0) + np.array([0, 0.9, 0])
    for j, p in enumerate(parents):
        glob[:, j] = rots[:, j] if p < 0 else glob[:, p] @ rots[:, j]
        pos[:, j] = root if p < 0 else pos[:, p] + np.einsum("tij,j->ti", glob[:, p], offsets[j])
    return pos, offsets


def test_helpers_match_scipy(rng):
    mats = Rotation.random(64, random_state=1).as_matrix()
    q = matrix_to_quaternion(mats[:, None])[:, 0]  # [64, 1, 4] -> continuity runs along axis 0
    ref = Rotation.from_matrix(mats).as_quat()
    np.testing.assert_allclose(np.abs(np.sum(q * ref, -1)), 1.0, atol=1e-9)
    u, v = rng.normal(size=(100, 3)), rng.normal(size=(100, 3))
    s = swing(u, v)
    np.testing.assert_allclose(np.linalg.det(s), 1.0, atol=1e-9)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", s, u / np.linalg.norm(u, axis=1, keepdims=True)),
                               v / np.linalg.norm(v, axis=1, keepdims=True), atol=1e-9)
    # Opposite vectors still give a proper rotation that flips u.
    flip = swing(np.array([[0.0, 1, 0]]), np.array([[0.0, -2, 0]]))[0]
    np.testing.assert_allclose(flip @ [0, 1, 0], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(flip), 1.0)
    # Kabsch recovers a known rotation.
    truth = Rotation.random(8, random_state=2).as_matrix()
    pts = rng.normal(size=(5, 3))
    np.testing.assert_allclose(kabsch(pts, np.einsum("tij,nj->tni", truth, pts)), truth, atol=1e-9)


def test_quaternions_are_sign_continuous():
    angles = np.linspace(0, 4 * np.pi, 200)
    mats = Rotation.from_rotvec(angles[:, None] * [0, 1, 0]).as_matrix()
    q = matrix_to_quaternion(mats)
    assert (np.sum(q[1:] * q[:-1], -1) > 0).all()


def test_rest_pose_is_a_tpose_with_real_lengths(parity):
    fitted = fit_motion(parity["real_joints"], symmetric=False)
    rest = fitted.rig.rest_positions()
    names = HUMANML3D.joint_names
    ix = {n: i for i, n in enumerate(names)}
    # Arms horizontal (T-pose), legs and spine vertical, left at +X.
    for side, sign in (("left", 1), ("right", -1)):
        arm = rest[[ix[f"{side}_collar"], ix[f"{side}_shoulder"], ix[f"{side}_elbow"], ix[f"{side}_wrist"]]]
        assert np.ptp(arm[1:, 1]) < 1e-9
        assert np.all(sign * np.diff(arm[:, 0]) > 0)
        assert rest[ix[f"{side}_ankle"], 1] < rest[ix[f"{side}_knee"], 1] < rest[ix[f"{side}_hip"], 1] < 0
    assert rest[ix["neck"], 1] > rest[ix["spine3"], 1] > rest[ix["spine1"], 1] > 0
    assert rest[ix["head"], 2] > rest[ix["neck"], 2]  # the dataset's head joint sits in front of the neck
    # Offsets carry the motion's own bone lengths.
    lengths = np.linalg.norm(fitted.rig.offsets, axis=1)
    np.testing.assert_allclose(lengths, bone_lengths(parity["real_joints"].astype(np.float64), HUMANML3D.parents), atol=1e-9)


@pytest.mark.parametrize("lengths", ["mean", "first"])
@pytest.mark.parametrize("key", ["real_joints", "variant_joints"])
def test_real_motion_round_trips_exactly(parity, key, lengths):
    """The fitter alone (the rest pose following the motion's own shape): exact to float rounding.
    Exports default to a symmetric rest pose, a few millimetres off (tests/test_export_rigs.py)."""
    fitted = fit_motion(parity[key], lengths=lengths, symmetric=False)
    err = fitted.errors()
    assert err.shape == (170, 22)
    assert err.max() < 1e-4, f"{key}: max {err.max():.2e} m"
    loc = fitted.rig.local_rotations
    np.testing.assert_allclose(loc @ np.swapaxes(loc, -1, -2), np.broadcast_to(np.eye(3), loc.shape), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(loc), 1.0, atol=1e-9)


def test_independent_rigid_motion_round_trips(rng):
    joints, offsets = random_rigid_motion(rng)
    fitted = fit_motion(joints, symmetric=False)
    assert fitted.errors().max() < 1e-6
    np.testing.assert_allclose(np.linalg.norm(fitted.rig.offsets, axis=1), np.linalg.norm(offsets, axis=1), atol=1e-9)


def test_noisy_motion_error_is_bounded_by_the_length_mismatch(parity, rng):
    """With one fixed skeleton, length wobble cannot be reproduced; aiming each bone at its target keeps
    a single-child joint's error within its parent's error plus that bone's length mismatch."""
    joints = parity["real_joints"].astype(np.float64) + smooth_noise(rng, (170, 22, 3), 0.01)
    fitted = fit_motion(joints, symmetric=False)
    err = fitted.errors()
    par = np.array(HUMANML3D.parents)
    skel = rig_skeleton(HUMANML3D)
    length = np.linalg.norm(fitted.rig.offsets, axis=1)
    per_frame = np.linalg.norm(joints - joints[:, np.maximum(par, 0)], axis=-1)
    for c in range(1, 22):
        p = par[c]
        if len(skel.children(p)) == 1:
            bound = err[:, p] + np.abs(per_frame[:, c] - length[c]) + 1e-9
            assert (err[:, c] <= bound).all(), HUMANML3D.joint_names[c]
    assert err.mean() < 0.02
    # The mean-length skeleton does at least as well on average as the first frame's.
    assert err.mean() <= fit_motion(joints, lengths="first", symmetric=False).errors().mean() + 1e-9


def test_kit_is_converted_to_metres(parity):
    kit = parity["joints21"][0]
    fitted = fit_motion(MotionFile(joints=kit, skeleton="kit", fps=KIT.fps), symmetric=False)
    assert fitted.fps == KIT.fps
    assert np.linalg.norm(fitted.rig.offsets, axis=1).max() < 1.0  # metres, not millimetres
    np.testing.assert_allclose(fitted.joints, kit / 1000.0, rtol=1e-6)


def test_bad_input_is_named():
    with pytest.raises(ShapeError, match="joints"):
        fit_motion(np.zeros((10, 22)))
    with pytest.raises(ShapeError, match="22"):
        fit_motion(np.zeros((10, 21, 3)), skeleton="humanml3d")
    with pytest.raises(ShapeError, match="no frames"):
        fit_motion(np.zeros((0, 22, 3)))
    bad = np.zeros((4, 22, 3))
    bad[1, 3, 0] = np.nan
    with pytest.raises(NonFiniteError, match="NaN"):
        fit_motion(bad)
    with pytest.raises(ShapeError, match="lengths"):
        fit_motion(np.zeros((4, 22, 3)), lengths="median")
    with pytest.raises(ValueError, match="lengths"):
        fit_rig(np.zeros((4, 22, 3)), rig_skeleton(HUMANML3D), np.ones(5))
