"""The per-joint keyframe mask of the fused guidance kernels (``pose_joint_mask``), called on
``ikmo._kin`` directly: on a keyframe only the masked joints count, with the mean over them,
and only they get gradient; no mask (or an all-true one) is today's loss bit for bit."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

from ikmo import _kin

B, T, J, D = 2, 14, 22, 263
SKEL = "humanml3d"


def _inputs(seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    pose_mask = np.zeros((B, T), bool)
    pose_mask[0, [2, 6, 11]] = True
    pose_mask[1, [3, 9]] = True
    traj_mask = np.zeros((B, T), bool)
    traj_mask[0, [0, 6, 13]] = True
    traj_mask[1, [5, 9]] = True
    return {
        "z": rng.uniform(-0.5, 0.5, (B, T, D)).astype(np.float32),
        "mean": np.zeros(D, np.float32),
        "std": np.ones(D, np.float32),
        "traj": rng.uniform(-1, 1, (B, T, 3)).astype(np.float32),
        "traj_mask": traj_mask,
        "pose": rng.uniform(-0.8, 0.8, (B, T, J, 3)).astype(np.float32),
        "pose_mask": pose_mask,
    }


def _sparse_mask() -> np.ndarray:
    """The pelvis and a few joints per keyframe, different on each frame; keyframe (1, 3)
    keeps its pelvis only."""
    t, j = np.meshgrid(np.arange(T), np.arange(J), indexing="ij")
    mask = np.stack([(j + 3 * t + b) % 4 == 0 for b in range(B)])
    mask[..., 0] = True
    mask[1, 3] = False
    mask[1, 3, 0] = True
    return mask


def _loss_grad(a: dict[str, np.ndarray], z: np.ndarray | None = None, **kw):
    return _kin.guidance_loss_grad(
        a["z"] if z is None else z, a["mean"], a["std"], a["traj"], a["traj_mask"], a["pose"], a["pose_mask"], SKEL, **kw
    )


def _descend(a: dict[str, np.ndarray], **kw) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    z = a["z"].copy()
    step = np.full(B, 0.2, np.float32)
    losses = _kin.guidance_descend(
        z, a["mean"], a["std"], a["traj"], a["traj_mask"], a["pose"], a["pose_mask"], SKEL, step, None, 4, True, 2.0, **kw
    )
    return z, losses


def _assert_bitwise_equal(x, y) -> None:
    for u, v in zip(x, y, strict=True):
        u, v = np.asarray(u), np.asarray(v)
        assert u.dtype == v.dtype and u.shape == v.shape
        assert u.tobytes() == v.tobytes()


def test_the_mask_and_the_joint_paths_are_the_trailing_optional_arguments() -> None:
    """Added after every older argument, so positional callers of earlier builds still work."""
    tail = ["pose_joint_mask", "world_path", "world_path_mask", "body_path", "body_path_mask"]
    for fn in (_kin.guidance_loss_grad, _kin.guidance_descend):
        params = list(inspect.signature(fn).parameters.values())[-len(tail):]
        assert [p.name for p in params] == tail and all(p.default is None for p in params)


def test_no_mask_and_an_all_true_mask_are_bit_identical() -> None:
    a = _inputs()
    all_true = np.ones((B, T, J), bool)
    _assert_bitwise_equal(_loss_grad(a), _loss_grad(a, pose_joint_mask=None))
    _assert_bitwise_equal(_loss_grad(a), _loss_grad(a, pose_joint_mask=all_true))
    z0, l0 = _descend(a)
    z1, l1 = _descend(a, pose_joint_mask=all_true)
    assert not np.array_equal(z0, a["z"])  # the descent moved
    _assert_bitwise_equal((z0, *l0), (z1, *l1))


def test_masked_joints_targets_have_no_effect() -> None:
    a = _inputs(1)
    mask = _sparse_mask()
    garbage = dict(a)
    garbage["pose"] = a["pose"].copy()
    hidden = ~mask
    garbage["pose"][hidden] = np.where(np.arange(hidden.sum()) % 2 == 0, 1e3, np.nan)[:, None]
    clean, dirty = _loss_grad(a, pose_joint_mask=mask), _loss_grad(garbage, pose_joint_mask=mask)
    _assert_bitwise_equal(clean, dirty)
    _assert_bitwise_equal(_descend(a, pose_joint_mask=mask)[1], _descend(garbage, pose_joint_mask=mask)[1])
    # ...and the mask does change the loss (the test above could not pass by ignoring it).
    assert not np.array_equal(clean[1], _loss_grad(a)[1])


def test_the_pose_term_is_the_mean_over_the_masked_joints() -> None:
    """An independent recomputation: joints from ``recover_joints``, keyframes placed by
    ``align_pose``, the per-frame mean distance over the masked joints in numpy."""
    a = _inputs(2)
    mask = _sparse_mask()
    l_traj, l_pose, alpha, _ = _loss_grad(a, pose_joint_mask=mask)
    joints = _kin.recover_joints(a["z"], SKEL).astype(np.float64)
    placed = _kin.align_pose(joints.astype(np.float32), a["pose"], a["pose_mask"], a["traj"], a["traj_mask"])
    for b in range(B):
        frames = [t for t in range(T) if a["pose_mask"][b, t]]
        per_frame = [np.linalg.norm(placed[b, t] - joints[b, t], axis=-1)[mask[b, t]].mean() for t in frames]
        np.testing.assert_allclose(l_pose[b], np.mean(per_frame), rtol=1e-5)
        traj = [t for t in range(T) if a["traj_mask"][b, t]]
        ref_traj = np.mean([np.linalg.norm(joints[b, t, 0] - a["traj"][b, t]) for t in traj])
        np.testing.assert_allclose(l_traj[b], ref_traj, rtol=1e-5)
        np.testing.assert_allclose(alpha[b], l_traj[b] / (l_traj[b] + l_pose[b]), rtol=1e-6)


def test_masked_gradient_matches_finite_differences() -> None:
    a = _inputs(3)
    mask = _sparse_mask()
    _, _, alpha, grad = _loss_grad(a, pose_joint_mask=mask)
    alpha = alpha.astype(np.float64)

    def loss(z: np.ndarray) -> np.ndarray:
        lt, lp, _, _ = _loss_grad(a, z, pose_joint_mask=mask)
        return alpha * lt + (1 - alpha) * lp

    eps = 1e-2
    probes = [(0, 6, d) for d in range(67)] + [(1, 3, d) for d in range(67)] + [(1, 9, 4), (0, 0, 0), (0, 2, 30)]
    for b, t, d in probes:
        zp, zm = a["z"].copy(), a["z"].copy()
        zp[b, t, d] += eps
        zm[b, t, d] -= eps
        fd = (loss(zp)[b] - loss(zm)[b]) / (2 * eps)
        assert abs(fd - grad[b, t, d]) < 3e-3 * (1 + abs(fd)), (b, t, d, fd, grad[b, t, d])
    # Joints outside the mask of a keyframe get no gradient from it: frame (1, 3) keeps only
    # its pelvis and has no trajectory target, so its joint-position dims are exactly zero.
    assert np.all(grad[1, 3, 4:67] == 0)
    assert np.any(_loss_grad(a)[3][1, 3, 4:67] != 0)


def test_a_mask_of_the_wrong_shape_is_named() -> None:
    a = _inputs()
    bad = np.ones((B, T, J - 1), bool)
    with pytest.raises(_kin.KinMismatchError, match="pose_joint_mask"):
        _loss_grad(a, pose_joint_mask=bad)
    z = a["z"].copy()
    with pytest.raises(_kin.KinMismatchError, match="pose_joint_mask"):
        _kin.guidance_descend(
            z, a["mean"], a["std"], a["traj"], a["traj_mask"], a["pose"], a["pose_mask"], SKEL,
            np.ones(B, np.float32), None, 3, False, pose_joint_mask=np.ones((B, T), bool)[..., None],
        )
    np.testing.assert_array_equal(z, a["z"])  # nothing was changed


def test_a_keyframe_whose_mask_is_empty_is_no_keyframe() -> None:
    a = _inputs(4)
    mask = np.ones((B, T, J), bool)
    mask[0, 6] = False
    fewer = dict(a)
    fewer["pose_mask"] = a["pose_mask"].copy()
    fewer["pose_mask"][0, 6] = False
    _assert_bitwise_equal(_loss_grad(a, pose_joint_mask=mask), _loss_grad(fewer))
    _assert_bitwise_equal(_descend(a, pose_joint_mask=mask)[1], _descend(fewer)[1])
