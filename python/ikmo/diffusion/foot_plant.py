"""Foot planting: the sampler's last stage holds grounded feet still.

A small diffusion model lets a planted foot drift (the foot-skating ratio of the shipped model
is 2.5x that of real motions, with or without Motion Optimization). After the last reverse
step, planting runs a short gradient descent on the world-space positions of the leg joints
below each hip, minimising

``E = Σ_{t, foot} m_t ‖Δ_xz p_foot(t)‖² + w_bone Σ_{t, bone} (‖p_child − p_parent‖ − ℓ_bone)²``

where ``m_t`` marks the transitions ``t → t+1`` in which the foot's toe is below ``height`` in
both frames (the skating metric's grounded test), optionally also predicted in contact by the
model (``use_contacts``), the feet are the ankle and the toe, and ``ℓ_bone`` is each leg bone's
median length in the motion before planting. The pelvis, the hips and every keyframe frame
stay exactly where they are, so the controls keep the accuracy Motion Optimization gave them;
where the pelvis travels beyond the leg's reach the bone term lets the foot slide instead of
stretching the leg. The result is written back into the features' root-relative joint
positions, so the features and the joints recovered from them agree (the joint-space clean-up
of :mod:`ikmo.postprocess` changes the joints only).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch

from ikmo.kinematics import qrot, recover_from_ric, root_rotation_and_position
from ikmo.skeleton import Skeleton


@dataclass(frozen=True)
class FootPlantConfig:
    """Strength of foot planting (:func:`plant_feet`)."""

    iters: int = 500
    # Gradient step. E's Hessian is at most 8 (velocity, a path Laplacian with weight 2) plus
    # 8·bone_weight (the leg chain's), so plain descent is stable for step·(8 + 8·bone_weight) < 2.
    step: float = 0.04
    height: float = 0.05  # m: a toe below this in two consecutive frames is grounded (the skating metric's test)
    # 4 rather than 1: on 32 held-out motions, FID 6.33 -> 6.29 for the same skating (0.085 vs 0.084).
    bone_weight: float = 4.0
    # Also require the model's predicted contact label (> 0.5). Off: the labels of the small
    # model miss contacts, and gating on them left skating at 0.110 against 0.084.
    use_contacts: bool = False

    def __post_init__(self) -> None:
        if self.iters < 0:
            raise ValueError(f"foot planting iters: expected >= 0, got {self.iters}")
        for name in ("step", "height", "bone_weight"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"foot planting {name}: expected a finite value >= 0, got {v}")
        if self.step * (8 + 8 * self.bone_weight) >= 2:
            limit = 2 / (8 + 8 * self.bone_weight)
            raise ValueError(f"foot planting step: {self.step} diverges with bone_weight {self.bone_weight}; expected < {limit:.4f}")

    def to_dict(self) -> dict:
        return asdict(self)


def leg_chains(skeleton: Skeleton) -> list[list[int]]:
    """Per side, the joints from the hip down to the toe (the hip's parent is the pelvis)."""
    chains = []
    for ankle, toe in (skeleton.feet_left, skeleton.feet_right):
        chain = [toe]
        while skeleton.parents[chain[-1]] > 0:
            chain.append(skeleton.parents[chain[-1]])
        chain.reverse()
        if len(chain) < 3 or ankle not in chain:
            raise ValueError(f"skeleton {skeleton.name}: foot joints {ankle}, {toe} are not on one leg below a hip")
        chains.append(chain)
    return chains


def grounded_transitions(
    joints: torch.Tensor, skeleton: Skeleton, cfg: FootPlantConfig, features: torch.Tensor, frame_mask: torch.Tensor
) -> torch.Tensor:
    """``[B, T-1, 2]``: per side, whether the foot is grounded in both frames of ``t → t+1``."""
    unit = skeleton.units_per_metre
    toes = [skeleton.feet_left[1], skeleton.feet_right[1]]
    low = joints[..., toes, 1] / unit < cfg.height  # [B, T, 2]
    if cfg.use_contacts:
        c = features[..., skeleton.slices.contacts]  # left ankle, left toe, right ankle, right toe
        low = low & (torch.stack([c[..., 0].maximum(c[..., 1]), c[..., 2].maximum(c[..., 3])], dim=-1) > 0.5)
    low = low & frame_mask[..., None]
    return low[:, 1:] & low[:, :-1]


def _bone_lengths(legs: torch.Tensor) -> torch.Tensor:
    """``[B, T, 2, L-1]`` lengths of the bones of leg chains ``[B, T, 2, L, 3]``."""
    return (legs[..., 1:, :] - legs[..., :-1, :]).norm(dim=-1)


def _energy_gradient(
    legs: torch.Tensor, planted: torch.Tensor, rest: torch.Tensor, bone_weight: float
) -> torch.Tensor:
    """``∂E/∂legs`` (metres) for leg chains ``[B, T, 2, L, 3]``: the velocity term on the last
    two joints (ankle, toe) over ``planted`` transitions, and the bone-length term."""
    grad = torch.zeros_like(legs)
    feet = legs[..., -2:, :]
    step = feet[:, 1:] - feet[:, :-1]  # [B, T-1, 2, 2, 3]
    step = step * planted[..., None, None].to(legs.dtype)
    step[..., 1] = 0.0  # horizontal only: heights are the model's
    grad[:, 1:, :, -2:] += 2 * step
    grad[:, :-1, :, -2:] -= 2 * step
    bone = legs[..., 1:, :] - legs[..., :-1, :]
    length = bone.norm(dim=-1, keepdim=True).clamp(min=1e-6)
    pull = 2 * bone_weight * (length - rest[..., None]) * bone / length
    grad[..., 1:, :] += pull
    grad[..., :-1, :] -= pull
    return grad


def descend_legs(
    legs: torch.Tensor, planted: torch.Tensor, rest: torch.Tensor, movable: torch.Tensor, cfg: FootPlantConfig, backend: str = "auto"
) -> torch.Tensor:
    """``cfg.iters`` gradient steps of E on leg chains ``legs [B, T, 2, L, 3]`` (metres), the
    joints below the hips of ``movable [B, T]`` frames moving: in Rust on the CPU when the
    extension is built (``backend="auto"``), else the torch loop (any device; the reference)."""
    from ikmo import kinematics
    from ikmo.kinematics import _rust

    if backend == "rust" or (backend == "auto" and legs.device.type == "cpu" and kinematics.backend() == "rust"):
        out = _rust.plant_descend(legs.detach().cpu().numpy(), planted.cpu().numpy(), rest.reshape(rest.shape[0], -1).cpu().numpy(),
                                  movable.cpu().numpy(), cfg.step, cfg.bone_weight, cfg.iters)  # fmt: skip
        return torch.from_numpy(out).to(legs.device, legs.dtype)
    below_hip = (torch.arange(legs.shape[3], device=legs.device) > 0).to(legs.dtype)  # the hips stay put
    moves = movable[..., None, None, None].to(legs.dtype) * below_hip[:, None]  # [B, T, 1, L, 1]
    for _ in range(cfg.iters):
        legs = legs - cfg.step * moves * _energy_gradient(legs, planted, rest, cfg.bone_weight)
    return legs


def plant_feet(
    features: torch.Tensor,
    skeleton: Skeleton,
    cfg: FootPlantConfig,
    frame_mask: torch.Tensor,
    fixed: torch.Tensor | None = None,
) -> torch.Tensor:
    """De-normalised ``features [B, T, D]`` with grounded feet held still (see the module
    docstring). ``frame_mask [B, T]`` marks each motion's real frames; frames marked in
    ``fixed [B, T]`` (keyframes) are not moved."""
    if cfg.iters == 0:
        return features
    unit = skeleton.units_per_metre
    x = features.float()
    joints = recover_from_ric(x, skeleton)
    chains = leg_chains(skeleton)
    if len({len(c) for c in chains}) != 1:
        raise ValueError(f"skeleton {skeleton.name}: the legs have different joint counts")
    index = torch.tensor(chains, device=x.device)  # [2, L]
    legs = joints[:, :, index] / unit  # [B, T, 2, L, 3], metres
    planted = grounded_transitions(joints, skeleton, cfg, x, frame_mask)
    lengths = _bone_lengths(legs)
    valid = frame_mask[..., None, None].expand_as(lengths)
    rest = torch.nanmedian(torch.where(valid, lengths, torch.nan), dim=1, keepdim=True).values  # [B, 1, 2, L-1]
    movable = frame_mask.clone()
    if fixed is not None:
        movable &= ~fixed.bool()
    legs = descend_legs(legs, planted, rest, movable, cfg)

    # Back to root-relative positions in the heading frame (the inverse of recover_from_ric).
    quat, root = root_rotation_and_position(x)
    offset = torch.stack([root[..., 0], torch.zeros_like(root[..., 0]), root[..., 2]], dim=-1)  # [B, T, 3]
    world = legs * unit - offset[:, :, None, None, :]
    local = qrot(quat[:, :, None, None, :].expand(*world.shape[:-1], 4), world)
    out = x.clone()
    ric = out[..., skeleton.slices.ric].reshape(*x.shape[:2], skeleton.n_joints - 1, 3)
    ric[:, :, index - 1] = local
    out[..., skeleton.slices.ric] = ric.reshape(*x.shape[:2], -1)
    return out.to(features.dtype)


__all__ = ["FootPlantConfig", "descend_legs", "grounded_transitions", "leg_chains", "plant_feet"]
