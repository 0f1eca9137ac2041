"""The fused guidance gradient: torch twin under gradcheck, Rust against the twin."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ikmo import kinematics
from ikmo.skeleton import HUMANML3D


def _inputs(rng: np.random.Generator, batch: int, frames: int, density: float, dtype=np.float32):
    dim = HUMANML3D.feature_dim
    mean = np.zeros(dim)
    mean[3] = 0.9
    mean[4:67] = rng.normal(0, 0.3, 63)
    std = rng.uniform(0.05, 0.3, dim)
    z = rng.normal(0, 1, (batch, frames, dim))
    traj = rng.normal(0, 1, (batch, frames, 3))
    traj[..., 1] += 0.9
    pose = rng.normal(0, 0.4, (batch, frames, 22, 3))
    traj_mask = rng.random((batch, frames)) < density
    pose_mask = rng.random((batch, frames)) < density
    traj_mask[:, 0] = True
    pose_mask[:, -1] = True
    return [a.astype(dtype) if a.dtype != bool else a for a in (z, mean, std, traj, traj_mask, pose, pose_mask)]


def test_twin_passes_gradcheck_in_float64() -> None:
    rng = np.random.default_rng(1)
    z, mean, std, traj, tm, pose, pm = _inputs(rng, 2, 7, 0.5, np.float64)
    args = [torch.from_numpy(a) for a in (mean, std, traj, tm, pose, pm)]
    zt = torch.from_numpy(z).requires_grad_(True)

    def losses(zz: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        # alpha is detached by design, so check the two differentiable terms themselves.
        out = kinematics.guidance_loss(zz, *args)
        return out.l_traj, out.l_pose

    assert torch.autograd.gradcheck(losses, (zt,), eps=1e-6, atol=1e-5)


@pytest.mark.parametrize("density", [0.02, 0.25, 1.0])
def test_rust_gradient_matches_twin(density: float) -> None:
    rng = np.random.default_rng(int(density * 100))
    z, mean, std, traj, tm, pose, pm = _inputs(rng, 4, 196, density)
    rust = kinematics.guidance_loss_grad(z, mean, std, traj, tm, pose, pm)
    twin = kinematics.guidance_grad_torch(*(torch.from_numpy(a.astype(np.float64) if a.dtype != bool else a) for a in (z, mean, std, traj, tm, pose, pm)))
    np.testing.assert_allclose(rust.l_traj, twin.l_traj.numpy(), rtol=1e-4)
    np.testing.assert_allclose(rust.l_pose, twin.l_pose.numpy(), rtol=1e-4)
    g_twin = twin.grad.numpy()
    for b in range(z.shape[0]):
        rel = np.linalg.norm(rust.grad[b] - g_twin[b]) / np.linalg.norm(g_twin[b])
        assert rel < 1e-4, f"sequence {b}: relative gradient error {rel:.2e}"


def test_only_position_dims_get_gradient() -> None:
    rng = np.random.default_rng(3)
    z, mean, std, traj, tm, pose, pm = _inputs(rng, 2, 30, 0.5)
    grad = kinematics.guidance_loss_grad(z, mean, std, traj, tm, pose, pm).grad
    assert np.all(grad[..., 67:] == 0)
    assert np.abs(grad[..., :67]).sum() > 0


def test_trajectory_only_and_pose_only() -> None:
    rng = np.random.default_rng(4)
    z, mean, std, traj, tm, pose, pm = _inputs(rng, 1, 20, 0.5)
    none = np.zeros_like(tm)
    only_traj = kinematics.guidance_loss_grad(z, mean, std, traj, tm, pose, none)
    assert only_traj.l_pose[0] == 0 and only_traj.l_traj[0] > 0
    only_pose = kinematics.guidance_loss_grad(z, mean, std, traj, none, pose, pm)
    assert only_pose.l_traj[0] == 0 and only_pose.l_pose[0] > 0
    # With no pose frame, alpha = 1: the gradient is that of L_traj alone.
    twin = kinematics.guidance_grad_torch(*(torch.from_numpy(a) for a in (z, mean, std, traj, tm, pose, none)))
    np.testing.assert_allclose(only_traj.grad, twin.grad.numpy(), atol=1e-5)


def test_descending_the_gradient_reduces_the_loss() -> None:
    rng = np.random.default_rng(5)
    z, mean, std, traj, tm, pose, pm = _inputs(rng, 2, 60, 0.1)
    first = kinematics.guidance_loss_grad(z, mean, std, traj, tm, pose, pm)
    losses = []
    for _ in range(20):
        res = kinematics.guidance_loss_grad(z, mean, std, traj, tm, pose, pm)
        losses.append(float(np.sum(kinematics.adaptive_alpha(res.l_traj, res.l_pose) * res.l_traj)))
        z = z - 0.05 * res.grad
    last = kinematics.guidance_loss_grad(z, mean, std, traj, tm, pose, pm)
    assert np.all(last.l_traj + last.l_pose < first.l_traj + first.l_pose)


def test_dispatch_picks_rust_on_cpu() -> None:
    rng = np.random.default_rng(7)
    args = [torch.from_numpy(a) for a in _inputs(rng, 1, 10, 0.5)]
    auto = kinematics.guidance_grad(*args)
    torch_path = kinematics.guidance_grad(*args, backend="torch")
    assert torch.allclose(auto.grad, torch_path.grad, atol=1e-5)
    with pytest.raises(ValueError, match="backend"):
        kinematics.guidance_grad(*args, backend="cuda-magic")


def test_joint_loss_gradient_matches_twin() -> None:
    rng = np.random.default_rng(8)
    z, mean, std, _, _, pose, _ = _inputs(rng, 3, 50, 0.3)
    mask = rng.random(pose.shape[:3]) < 0.1
    loss, grad = kinematics.joint_loss_grad(z, mean, std, pose, mask)
    t_args = [torch.from_numpy(a.astype(np.float64) if a.dtype != bool else a) for a in (z, mean, std, pose, mask)]
    t_loss, t_grad = kinematics.joint_loss_grad(*t_args, backend="torch")
    np.testing.assert_allclose(loss, t_loss.numpy(), rtol=1e-4)
    for b in range(3):
        rel = np.linalg.norm(grad[b] - t_grad[b].numpy()) / np.linalg.norm(t_grad[b].numpy())
        assert rel < 1e-4


# --- Per-joint keyframes (Controls.joint_mask) ----------------------------------------------

needs_rust_joint_mask = pytest.mark.skipif(
    not kinematics._rust.has_joint_mask(), reason="this build of ikmo._kin has no pose_joint_mask yet"
)


def _joint_mask(rng: np.random.Generator, pose: np.ndarray, keep: float = 0.5) -> np.ndarray:
    mask = rng.random(pose.shape[:3]) < keep
    mask[..., 0] = True  # Align places the pose by its pelvis
    return mask


def _t(*arrays):
    return [torch.from_numpy(a.astype(np.float64) if a.dtype != bool else a) for a in arrays]


def test_twin_pose_loss_is_the_mean_over_the_kept_joints() -> None:
    """Against an independent computation: the Rust Align and recovery, then numpy means."""
    rng = np.random.default_rng(21)
    z, mean, std, traj, tm, pose, pm = _inputs(rng, 2, 30, 0.3)
    jm = _joint_mask(rng, pose)
    twin = kinematics.guidance_loss(*_t(z, mean, std, traj, tm, pose, pm, jm)[:7], joint_mask=torch.from_numpy(jm))
    joints = kinematics.recover_joints(z * std + mean)
    placed = kinematics.align_pose(joints, pose, pm, traj, tm)
    dist = np.linalg.norm(placed - joints, axis=-1)  # [B, T, J]
    per_frame = (dist * jm).sum(-1) / jm.sum(-1)
    expected = [per_frame[b][pm[b]].mean() for b in range(2)]
    np.testing.assert_allclose(twin.l_pose.numpy(), expected, rtol=1e-5)
    everything = kinematics.guidance_loss(*_t(z, mean, std, traj, tm, pose, pm))
    assert not np.allclose(everything.l_pose.numpy(), expected, rtol=1e-3)  # the mask matters
    np.testing.assert_array_equal(twin.l_traj.numpy(), everything.l_traj.numpy())


def test_twin_ignores_the_left_out_joints_targets_and_passes_gradcheck() -> None:
    rng = np.random.default_rng(22)
    z, mean, std, traj, tm, pose, pm = _inputs(rng, 2, 7, 0.6, np.float64)
    jm = _joint_mask(rng, pose)
    guessed = pose.copy()
    guessed[~jm] = np.nan  # what an estimator could not see
    args = [torch.from_numpy(a) for a in (mean, std, traj, tm)]
    m = torch.from_numpy(jm)
    a = kinematics.guidance_grad_torch(torch.from_numpy(z), *args, torch.from_numpy(pose), torch.from_numpy(pm), joint_mask=m)
    b = kinematics.guidance_grad_torch(torch.from_numpy(z), *args, torch.from_numpy(guessed), torch.from_numpy(pm), joint_mask=m)
    for x, y in zip(a, b, strict=True):
        torch.testing.assert_close(x, y, rtol=0, atol=0)

    def losses(zz: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = kinematics.guidance_loss(zz, *args, torch.from_numpy(guessed), torch.from_numpy(pm), joint_mask=m)
        return out.l_traj, out.l_pose

    assert torch.autograd.gradcheck(losses, (torch.from_numpy(z).requires_grad_(True),), eps=1e-6, atol=1e-5)


@needs_rust_joint_mask
@pytest.mark.parametrize("density", [0.05, 0.5])
def test_rust_gradient_matches_twin_with_a_partial_joint_mask(density: float) -> None:
    rng = np.random.default_rng(int(density * 100) + 30)
    z, mean, std, traj, tm, pose, pm = _inputs(rng, 3, 120, density)
    jm = _joint_mask(rng, pose, keep=0.4)
    rust = kinematics.guidance_loss_grad(z, mean, std, traj, tm, pose, pm, joint_mask=jm)
    twin = kinematics.guidance_grad_torch(*_t(z, mean, std, traj, tm, pose, pm), joint_mask=torch.from_numpy(jm))
    np.testing.assert_allclose(rust.l_traj, twin.l_traj.numpy(), rtol=1e-4)
    np.testing.assert_allclose(rust.l_pose, twin.l_pose.numpy(), rtol=1e-4)
    for b in range(z.shape[0]):
        g = twin.grad[b].numpy()
        rel = np.linalg.norm(rust.grad[b] - g) / np.linalg.norm(g)
        assert rel < 1e-4, f"sequence {b}: relative gradient error {rel:.2e}"


@needs_rust_joint_mask
def test_rust_ignores_the_left_out_joints_targets() -> None:
    rng = np.random.default_rng(31)
    z, mean, std, traj, tm, pose, pm = _inputs(rng, 2, 40, 0.3)
    jm = _joint_mask(rng, pose)
    guessed = pose.copy()
    guessed[~jm] = np.nan
    a = kinematics.guidance_loss_grad(z, mean, std, traj, tm, pose, pm, joint_mask=jm)
    b = kinematics.guidance_loss_grad(z, mean, std, traj, tm, guessed, pm, joint_mask=jm)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
