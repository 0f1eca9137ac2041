"""The differentiable torch twin of the ``ikmo-kin`` kernels (any device, under autograd).

``recover_from_ric`` and ``guidance_loss`` are written with plain torch operations
(following HumanML3D's quaternion code). They are the independent reference the Rust kernels
are tested against, and the path Motion Optimization takes off the CPU.
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from ikmo.kinematics.losses import GuidanceResult, adaptive_alpha
from ikmo.skeleton import Skeleton, resolve


def qinv(q: torch.Tensor) -> torch.Tensor:
    """Conjugate of ``[..., 4]`` quaternions (w, x, y, z)."""
    return torch.cat([q[..., :1], -q[..., 1:]], dim=-1)


def qrot(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate ``v [..., 3]`` by unit quaternions ``q [..., 4]`` (broadcast to ``v``'s batch).

    Both are flattened to contiguous ``[N, 4]`` / ``[N, 3]`` first: the cross products on a
    broadcast (stride-0) quaternion tensor run several times slower on the CPU."""
    shape = v.shape
    q = q.expand(*shape[:-1], 4).reshape(-1, 4)
    v = v.reshape(-1, 3)
    qvec = q[:, 1:]
    uv = torch.linalg.cross(qvec, v, dim=-1)
    uuv = torch.linalg.cross(qvec, uv, dim=-1)
    return (v + 2 * (q[:, :1] * uv + uuv)).reshape(shape)


def root_angle(features: torch.Tensor) -> torch.Tensor:
    """Half the root's accumulated y-rotation per frame ``[..., T]`` (the quaternion angle
    HumanML3D integrates from the rotation velocity in feature 0)."""
    rot_vel = features[..., 0]
    return torch.cumsum(torch.cat([torch.zeros_like(rot_vel[..., :1]), rot_vel[..., :-1]], dim=-1), dim=-1)


def unrotate_yaw(angle: torch.Tensor, x: torch.Tensor, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(x, z)`` rotated by ``qinv`` of the root quaternion ``(cos a, 0, sin a, 0)``: a turn
    by ``-2a`` about y, written as the 2-D rotation it is (HumanML3D's two cross products per
    joint compute the same numbers with four times the work)."""
    c, s = torch.cos(2 * angle), torch.sin(2 * angle)
    return x * c - z * s, x * s + z * c


def root_rotation_and_position(features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Root y-rotation quaternions ``[..., T, 4]`` and root positions ``[..., T, 3]``."""
    angle = root_angle(features)
    zeros = torch.zeros_like(angle)
    quat = torch.stack([torch.cos(angle), zeros, torch.sin(angle), zeros], dim=-1)
    return quat, _root_position(features, angle)


def _root_position(features: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    # Frame t moves by the velocity stored at t - 1, turned into the world frame.
    vx, vz = (torch.cat([torch.zeros_like(v[..., :1]), v[..., :-1]], dim=-1) for v in (features[..., 1], features[..., 2]))
    dx, dz = unrotate_yaw(angle, vx, vz)
    return torch.stack([torch.cumsum(dx, dim=-1), features[..., 3], torch.cumsum(dz, dim=-1)], dim=-1)


def recover_from_ric(features: torch.Tensor, skeleton: str | Skeleton = "humanml3d") -> torch.Tensor:
    """Features ``[..., T, D]`` → global joints ``[..., T, J, 3]`` (HumanML3D ``recover_from_ric``);
    the torch twin, on any device."""
    skel = resolve(skeleton)
    j = skel.n_joints
    if features.shape[-1] != skel.feature_dim:
        raise ValueError(f"features: last dimension must be {skel.feature_dim} for {skel.name}, got {features.shape[-1]}")
    angle = root_angle(features)
    root = _root_position(features, angle)
    local = features[..., 4 : 4 + 3 * (j - 1)].reshape(*features.shape[:-1], j - 1, 3)
    x, z = unrotate_yaw(angle[..., None], local[..., 0], local[..., 2])
    joints = torch.stack([x + root[..., None, 0], local[..., 1], z + root[..., None, 2]], dim=-1)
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
    joint_mask: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-frame distances ``[B, T]`` in metres of ``joints [B, T, J, 3]`` from the controls
    (torch twin): the pelvis from its trajectory point, and the mean joint distance from the
    keyframe pose placed by :func:`align`, over the joints ``joint_mask [B, T, J]`` keeps
    (default all; Align always places the pose by its pelvis). Uncontrolled frames and left-out
    joints read their (possibly NaN) targets as zeros, so their entries are finite but
    meaningless: mask them."""
    unit = resolve(skeleton).units_per_metre
    traj_mask = traj_mask.bool()
    targets = pose_mask.bool()[..., None] if joint_mask is None else pose_mask.bool()[..., None] & joint_mask.bool()
    traj = torch.where(traj_mask[..., None], traj, torch.zeros_like(traj))
    pose = torch.where(targets[..., None], pose, torch.zeros_like(pose))
    traj_dist = _safe_norm((joints[..., 0, :] - traj) / unit)
    joint_dist = _safe_norm((align(joints, pose, traj, traj_mask) - joints) / unit)
    if joint_mask is None:
        return traj_dist, joint_dist.mean(-1)
    m = joint_mask.to(joint_dist.dtype)
    return traj_dist, (joint_dist * m).sum(-1) / m.sum(-1).clamp(min=1)


def body_positions(features: torch.Tensor, skeleton: str | Skeleton = "humanml3d") -> torch.Tensor:
    """``[..., T, J, 3]`` each joint in the body frame: relative to the pelvis, turned by the
    root's heading (the features' root-relative positions less the pelvis height). The frame
    (the pelvis height) is detached: a body-relative target moves its joint, not the body."""
    skel = resolve(skeleton)
    j = skel.n_joints
    local = features[..., 4 : 4 + 3 * (j - 1)].reshape(*features.shape[:-1], j - 1, 3)
    height = features[..., 3].detach()
    shift = torch.stack([torch.zeros_like(height), height, torch.zeros_like(height)], dim=-1)[..., None, :]
    return torch.cat([torch.zeros_like(local[..., :1, :]), local - shift], dim=-2)


def path_distances(
    features: torch.Tensor, joints: torch.Tensor, paths: dict[str, torch.Tensor], skeleton: str | Skeleton = "humanml3d"
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(summed distance [B], count [B])`` in metres of the joint-path targets in ``paths``
    (``world_path``/``body_path`` with their ``_mask``; see :class:`ikmo.control.Controls`)."""
    skel = resolve(skeleton)
    total = joints.new_zeros(joints.shape[0])
    count = joints.new_zeros(joints.shape[0])
    for kind, positions in (("world_path", lambda: joints), ("body_path", lambda: body_positions(features, skel))):
        if kind not in paths:
            continue
        mask = paths[f"{kind}_mask"].bool()
        target = torch.where(mask[..., None], paths[kind].to(joints.dtype), torch.zeros_like(joints))
        dist = _safe_norm((positions() - target) / skel.units_per_metre)
        m = mask.to(joints.dtype)
        total = total + (dist * m).sum(dim=(-1, -2))
        count = count + m.sum(dim=(-1, -2))
    return total, count


def guidance_loss(
    z: torch.Tensor, mean: torch.Tensor, std: torch.Tensor,
    traj: torch.Tensor, traj_mask: torch.Tensor, pose: torch.Tensor, pose_mask: torch.Tensor,
    skeleton: str | Skeleton = "humanml3d", joint_mask: torch.Tensor | None = None,
    paths: dict[str, torch.Tensor] | None = None,
) -> GuidanceLosses:  # fmt: skip
    """The Motion Optimization loss of normalised features ``z [B, T, D]`` (torch twin; see
    ikmo-kin's ``guidance`` module for the formulas); ``alpha`` is detached, as the paper treats
    it. ``paths``: joint-path targets, counted with the trajectory in ``l_traj``."""
    skel = resolve(skeleton)
    features = z * std + mean
    joints = recover_from_ric(features, skel)
    traj_dist, pose_dist = control_distances(joints, traj, traj_mask, pose, pose_mask, skel, joint_mask)
    tm = traj_mask.to(joints.dtype)
    pm = pose_mask.to(joints.dtype)
    traj_sum, traj_n = (traj_dist * tm).sum(-1), tm.sum(-1)
    if paths:
        path_sum, path_n = path_distances(features, joints, paths, skel)
        traj_sum, traj_n = traj_sum + path_sum, traj_n + path_n
    l_traj = traj_sum / traj_n.clamp(min=1)
    l_pose = (pose_dist * pm).sum(-1) / pm.sum(-1).clamp(min=1)
    alpha = adaptive_alpha(l_traj, l_pose).detach()
    return GuidanceLosses(l_traj, l_pose, alpha, alpha * l_traj + (1 - alpha) * l_pose)


def guidance_grad_torch(
    z, mean, std, traj, traj_mask, pose, pose_mask, skeleton="humanml3d", joint_mask=None, paths=None
) -> GuidanceResult:
    """Gradient of :func:`guidance_loss` by autograd of the torch twin (any device)."""
    with torch.enable_grad():
        zz = z.detach().requires_grad_(True)
        losses = guidance_loss(zz, mean, std, traj, traj_mask, pose, pose_mask, skeleton, joint_mask, paths)
        (grad,) = torch.autograd.grad(losses.total.sum(), zz)
    return GuidanceResult(losses.l_traj.detach(), losses.l_pose.detach(), grad)


def joint_loss(z, mean, std, hint, mask, skeleton: str | Skeleton = "humanml3d") -> torch.Tensor:
    """OmniControl's guidance loss per sequence (torch twin): ``Σ_{t,j} m ‖joint − hint‖`` in metres."""
    skel = resolve(skeleton)
    joints = recover_from_ric(z * std + mean, skel)
    hint = torch.where(mask[..., None].bool(), hint, torch.zeros_like(hint))
    dist = _safe_norm((joints - hint) / skel.units_per_metre)
    return (dist * mask.to(dist.dtype)).sum(dim=(-1, -2))


def joint_loss_grad_torch(z, mean, std, hint, mask, skeleton: str | Skeleton = "humanml3d") -> tuple[torch.Tensor, torch.Tensor]:
    """``(loss [B], ∂loss/∂z)`` of :func:`joint_loss` by autograd of the torch twin (any device)."""
    with torch.enable_grad():
        zz = z.detach().requires_grad_(True)
        loss = joint_loss(zz, mean, std, hint, mask, skeleton)
        (grad,) = torch.autograd.grad(loss.sum(), zz)
    return loss.detach(), grad
