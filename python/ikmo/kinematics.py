"""Differentiable torch twin of the ``ikmo-kin`` kernels, and the CPU/GPU dispatch.

``recover_from_ric`` and ``guidance_loss`` are written with plain torch operations
(following HumanML3D's quaternion code) so they run on any device and under autograd. They
are the independent reference the Rust kernels are tested against, and the path guidance
takes on a GPU. On CPU, :func:`guidance_grad` uses the Rust gradient, 10x faster or more.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from ikmo.skeleton import Skeleton, resolve


def qinv(q: torch.Tensor) -> torch.Tensor:
    """Conjugate of ``[..., 4]`` quaternions (w, x, y, z)."""
    return torch.cat([q[..., :1], -q[..., 1:]], dim=-1)


def qrot(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate ``v [..., 3]`` by unit quaternions ``q [..., 4]``."""
    qvec = q[..., 1:]
    uv = torch.linalg.cross(qvec, v, dim=-1)
    uuv = torch.linalg.cross(qvec, uv, dim=-1)
    return v + 2 * (q[..., :1] * uv + uuv)


def root_rotation_and_position(features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Root y-rotation quaternions ``[..., T, 4]`` and root positions ``[..., T, 3]``."""
    rot_vel = features[..., 0]
    angle = torch.cumsum(torch.cat([torch.zeros_like(rot_vel[..., :1]), rot_vel[..., :-1]], dim=-1), dim=-1)
    zeros = torch.zeros_like(angle)
    quat = torch.stack([torch.cos(angle), zeros, torch.sin(angle), zeros], dim=-1)
    lin = features[..., :-1, 1:3]
    step = torch.stack([lin[..., 0], torch.zeros_like(lin[..., 0]), lin[..., 1]], dim=-1)
    step = torch.cat([torch.zeros_like(step[..., :1, :]), step], dim=-2)
    step = qrot(qinv(quat), step)
    pos = torch.cumsum(step, dim=-2)
    pos = torch.stack([pos[..., 0], features[..., 3], pos[..., 2]], dim=-1)
    return quat, pos


def recover_from_ric(features: torch.Tensor, skeleton: str | Skeleton = "humanml3d") -> torch.Tensor:
    """Features ``[..., T, D]`` → global joints ``[..., T, J, 3]`` (HumanML3D ``recover_from_ric``)."""
    skel = resolve(skeleton)
    j = skel.n_joints
    if features.shape[-1] != skel.feature_dim:
        raise ValueError(f"features: last dimension must be {skel.feature_dim} for {skel.name}, got {features.shape[-1]}")
    quat, root = root_rotation_and_position(features)
    local = features[..., 4 : 4 + 3 * (j - 1)].reshape(*features.shape[:-1], j - 1, 3)
    q = qinv(quat)[..., None, :].expand(*local.shape[:-1], 4)
    joints = qrot(q, local)
    offset = torch.stack([root[..., 0], torch.zeros_like(root[..., 0]), root[..., 2]], dim=-1)
    joints = joints + offset[..., None, :]
    return torch.cat([root[..., None, :], joints], dim=-2)


def align(
    gen: torch.Tensor, pose: torch.Tensor, traj: torch.Tensor, traj_mask: torch.Tensor
) -> torch.Tensor:
    """The paper's ``Align`` (differentiable in ``gen``): ``pose [..., T, J, 3]`` translated so
    its root sits on ``traj`` where ``traj_mask`` is set, else on the generated root's x/z."""
    pose_root = pose[..., 0, :]
    to_traj = traj - pose_root
    gen_root = gen[..., 0, :]
    to_gen = torch.stack(
        [gen_root[..., 0] - pose_root[..., 0], torch.zeros_like(pose_root[..., 1]), gen_root[..., 2] - pose_root[..., 2]],
        dim=-1,
    )
    delta = torch.where(traj_mask[..., None], to_traj, to_gen)
    return pose + delta[..., None, :]


class GuidanceLosses(NamedTuple):
    """Per-sequence losses ``[B]`` (m), the adaptive weight and the weighted total."""

    l_traj: torch.Tensor
    l_pose: torch.Tensor
    alpha: torch.Tensor
    total: torch.Tensor


def _safe_norm(x: torch.Tensor) -> torch.Tensor:
    """Euclidean norm over the last dim with a zero (not NaN) gradient at zero."""
    sq = (x * x).sum(-1)
    nonzero = sq > 0
    return torch.where(nonzero, torch.sqrt(torch.where(nonzero, sq, torch.ones_like(sq))), torch.zeros_like(sq))


def control_distances(
    joints: torch.Tensor,
    traj: torch.Tensor,
    traj_mask: torch.Tensor,
    pose: torch.Tensor,
    pose_mask: torch.Tensor,
    skeleton: str | Skeleton = "humanml3d",
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-frame distances ``[B, T]`` in metres of ``joints [B, T, J, 3]`` from the controls:
    the pelvis from its trajectory point, and the mean joint distance from the keyframe pose
    placed by :func:`align`. Uncontrolled frames read their (possibly NaN) targets as zeros,
    so their entries are finite but meaningless: mask them."""
    unit = resolve(skeleton).units_per_metre
    traj_mask = traj_mask.bool()
    traj = torch.where(traj_mask[..., None], traj, torch.zeros_like(traj))
    pose = torch.where(pose_mask.bool()[..., None, None], pose, torch.zeros_like(pose))
    traj_dist = _safe_norm((joints[..., 0, :] - traj) / unit)
    pose_dist = _safe_norm((align(joints, pose, traj, traj_mask) - joints) / unit).mean(-1)
    return traj_dist, pose_dist


def guidance_loss(
    z: torch.Tensor,
    mean: torch.Tensor,
    std: torch.Tensor,
    traj: torch.Tensor,
    traj_mask: torch.Tensor,
    pose: torch.Tensor,
    pose_mask: torch.Tensor,
    skeleton: str | Skeleton = "humanml3d",
) -> GuidanceLosses:
    """The Motion Optimization loss of normalised features ``z [B, T, D]`` (see ikmo-kin's
    ``guidance`` module for the formulas); ``alpha`` is detached, as the paper treats it."""
    skel = resolve(skeleton)
    joints = recover_from_ric(z * std + mean, skel)
    traj_dist, pose_dist = control_distances(joints, traj, traj_mask, pose, pose_mask, skel)
    tm = traj_mask.to(joints.dtype)
    pm = pose_mask.to(joints.dtype)
    l_traj = (traj_dist * tm).sum(-1) / tm.sum(-1).clamp(min=1)
    l_pose = (pose_dist * pm).sum(-1) / pm.sum(-1).clamp(min=1)

    total_raw = l_traj + l_pose
    alpha = torch.where(total_raw > 0, l_traj / torch.where(total_raw > 0, total_raw, 1), 0.5).detach()
    return GuidanceLosses(l_traj, l_pose, alpha, alpha * l_traj + (1 - alpha) * l_pose)


def joint_loss(z, mean, std, hint, mask, skeleton: str | Skeleton = "humanml3d") -> torch.Tensor:
    """OmniControl's guidance loss per sequence: ``Σ_{t,j} m ‖joint − hint‖`` in metres."""
    skel = resolve(skeleton)
    joints = recover_from_ric(z * std + mean, skel)
    hint = torch.where(mask[..., None].bool(), hint, torch.zeros_like(hint))
    dist = _safe_norm((joints - hint) / skel.units_per_metre)
    return (dist * mask.to(dist.dtype)).sum(dim=(-1, -2))


def joint_loss_grad(z, mean, std, hint, mask, skeleton: str | Skeleton = "humanml3d", backend: str = "auto"):
    """``(loss [B], ∂loss/∂z)`` of :func:`joint_loss`: Rust on CPU, autograd elsewhere."""
    if backend == "auto":
        from ikmo.kin import backend as kin_backend

        backend = "rust" if z.device.type == "cpu" and kin_backend() == "rust" else "torch"
    if backend == "rust":
        from ikmo import kin

        skel = resolve(skeleton)
        loss, grad = kin.joint_loss_grad(
            z.detach().float().numpy(), mean.float().numpy(), std.float().numpy(),
            hint.detach().float().numpy(), mask.numpy().astype(bool), skeleton=skel,
        )
        return torch.from_numpy(np.asarray(loss)).to(z.dtype), torch.from_numpy(grad).to(z.dtype)
    if backend != "torch":
        raise ValueError(f"backend: expected 'auto', 'rust' or 'torch', got {backend!r}")
    with torch.enable_grad():
        zz = z.detach().requires_grad_(True)
        loss = joint_loss(zz, mean, std, hint, mask, skeleton)
        (grad,) = torch.autograd.grad(loss.sum(), zz)
    return loss.detach(), grad


class GuidanceGrad(NamedTuple):
    """Losses ``[B]`` and the gradient with respect to ``z``."""

    l_traj: torch.Tensor
    l_pose: torch.Tensor
    grad: torch.Tensor


def guidance_grad_torch(z, mean, std, traj, traj_mask, pose, pose_mask, skeleton="humanml3d") -> GuidanceGrad:
    """Gradient by autograd of the twin (any device)."""
    with torch.enable_grad():
        zz = z.detach().requires_grad_(True)
        losses = guidance_loss(zz, mean, std, traj, traj_mask, pose, pose_mask, skeleton)
        (grad,) = torch.autograd.grad(losses.total.sum(), zz)
    return GuidanceGrad(losses.l_traj.detach(), losses.l_pose.detach(), grad)


def guidance_grad_rust(z, mean, std, traj, traj_mask, pose, pose_mask, skeleton="humanml3d") -> GuidanceGrad:
    """Gradient from the fused Rust kernel (CPU tensors)."""
    from ikmo import kin

    skel = resolve(skeleton)

    def np32(t: torch.Tensor) -> np.ndarray:
        return t.detach().to(torch.float32).numpy()

    res = kin.guidance_loss_grad(
        np32(z), np32(mean), np32(std), np32(traj), traj_mask.detach().numpy().astype(bool),
        np32(pose), pose_mask.detach().numpy().astype(bool), skeleton=skel,
    )
    return GuidanceGrad(
        torch.from_numpy(np.asarray(res.l_traj)).to(z.dtype),
        torch.from_numpy(np.asarray(res.l_pose)).to(z.dtype),
        torch.from_numpy(res.grad).to(z.dtype),
    )


def guidance_grad(z, mean, std, traj, traj_mask, pose, pose_mask, skeleton="humanml3d", backend: str = "auto") -> GuidanceGrad:
    """Motion Optimization gradient: Rust on CPU, the torch twin elsewhere (``backend``
    ``"auto"``, ``"rust"`` or ``"torch"``)."""
    if backend == "auto":
        from ikmo.kin import backend as kin_backend

        backend = "rust" if z.device.type == "cpu" and kin_backend() == "rust" else "torch"
    if backend == "rust":
        return guidance_grad_rust(z, mean, std, traj, traj_mask, pose, pose_mask, skeleton)
    if backend == "torch":
        return guidance_grad_torch(z, mean, std, traj, traj_mask, pose, pose_mask, skeleton)
    raise ValueError(f"backend: expected 'auto', 'rust' or 'torch', got {backend!r}")


class RustGuidanceLoss(torch.autograd.Function):
    """``α L_traj + (1-α) L_pose`` per sequence with the Rust gradient as its backward, so
    the fused kernel can sit inside an autograd graph on CPU."""

    @staticmethod
    def forward(ctx, z, mean, std, traj, traj_mask, pose, pose_mask, skeleton="humanml3d"):  # type: ignore[override]
        res = guidance_grad_rust(z, mean, std, traj, traj_mask, pose, pose_mask, skeleton)
        alpha = torch.where(res.l_traj + res.l_pose > 0, res.l_traj / (res.l_traj + res.l_pose).clamp(min=1e-30), 0.5)
        ctx.save_for_backward(res.grad)
        return alpha * res.l_traj + (1 - alpha) * res.l_pose

    @staticmethod
    def backward(ctx, grad_out):  # type: ignore[override]
        (grad,) = ctx.saved_tensors
        return grad * grad_out[:, None, None], None, None, None, None, None, None, None


__all__ = [
    "GuidanceGrad",
    "GuidanceLosses",
    "RustGuidanceLoss",
    "align",
    "guidance_grad",
    "guidance_grad_rust",
    "guidance_grad_torch",
    "guidance_loss",
    "joint_loss",
    "joint_loss_grad",
    "qinv",
    "qrot",
    "recover_from_ric",
    "root_rotation_and_position",
]
