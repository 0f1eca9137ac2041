"""The fused guidance gradient: torch twin under gradcheck, Rust against the twin."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ikmo import kin, kinematics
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
    rust = kin.guidance_loss_grad(z, mean, std, traj, tm, pose, pm)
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
    grad = kin.guidance_loss_grad(z, mean, std, traj, tm, pose, pm).grad
    assert np.all(grad[..., 67:] == 0)
    assert np.abs(grad[..., :67]).sum() > 0


def test_trajectory_only_and_pose_only() -> None:
    rng = np.random.default_rng(4)
    z, mean, std, traj, tm, pose, pm = _inputs(rng, 1, 20, 0.5)
    none = np.zeros_like(tm)
    only_traj = kin.guidance_loss_grad(z, mean, std, traj, tm, pose, none)
    assert only_traj.l_pose[0] == 0 and only_traj.l_traj[0] > 0
    only_pose = kin.guidance_loss_grad(z, mean, std, traj, none, pose, pm)
    assert only_pose.l_traj[0] == 0 and only_pose.l_pose[0] > 0
    # With no pose frame, alpha = 1: the gradient is that of L_traj alone.
    twin = kinematics.guidance_grad_torch(*(torch.from_numpy(a) for a in (z, mean, std, traj, tm, pose, none)))
    np.testing.assert_allclose(only_traj.grad, twin.grad.numpy(), atol=1e-5)


def test_descending_the_gradient_reduces_the_loss() -> None:
    rng = np.random.default_rng(5)
    z, mean, std, traj, tm, pose, pm = _inputs(rng, 2, 60, 0.1)
    first = kin.guidance_loss_grad(z, mean, std, traj, tm, pose, pm)
    losses = []
    for _ in range(20):
        res = kin.guidance_loss_grad(z, mean, std, traj, tm, pose, pm)
        losses.append(float(np.sum(kin.adaptive_alpha(res.l_traj, res.l_pose) * res.l_traj)))
        z = z - 0.05 * res.grad
    last = kin.guidance_loss_grad(z, mean, std, traj, tm, pose, pm)
    assert np.all(last.l_traj + last.l_pose < first.l_traj + first.l_pose)


def test_autograd_function_wraps_the_rust_gradient() -> None:
    rng = np.random.default_rng(6)
    z, mean, std, traj, tm, pose, pm = (torch.from_numpy(a) for a in _inputs(rng, 2, 16, 0.5))
    zz = z.clone().requires_grad_(True)
    loss = kinematics.RustGuidanceLoss.apply(zz, mean, std, traj, tm, pose, pm)
    loss.sum().backward()
    expected = kinematics.guidance_grad_torch(z, mean, std, traj, tm, pose, pm).grad
    assert torch.allclose(zz.grad, expected, atol=1e-5)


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
    loss, grad = kin.joint_loss_grad(z, mean, std, pose, mask)
    t_args = [torch.from_numpy(a.astype(np.float64) if a.dtype != bool else a) for a in (z, mean, std, pose, mask)]
    t_loss, t_grad = kinematics.joint_loss_grad(*t_args, backend="torch")
    np.testing.assert_allclose(loss, t_loss.numpy(), rtol=1e-4)
    for b in range(3):
        rel = np.linalg.norm(grad[b] - t_grad[b].numpy()) / np.linalg.norm(t_grad[b].numpy())
        assert rel < 1e-4
