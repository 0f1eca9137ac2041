"""Control signals: world-space trajectory and keyframe poses, how training draws them from
real motions, and how they become encoder inputs.

A :class:`Controls` holds, per batch element and frame, a pelvis target and a keyframe pose
with their validity masks, in the skeleton's units (metres for HumanML3D). Keyframe poses
keep their absolute heights; their x/z placement does not matter (Align moves them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import torch

from ikmo.errors import ShapeError, SpecError
from ikmo.model.config import ControlConfig
from ikmo.skeleton import Skeleton

#: The paper's sparsity levels: 1, 2, 5 frames, 25 % (49 of 196) and 100 % of the frames.
SPARSITY_LEVELS: tuple[str, ...] = ("1", "2", "5", "25%", "100%")


@dataclass
class Controls:
    """World-space controls of a batch: ``traj [B,T,3]``, ``traj_mask [B,T]``,
    ``poses [B,T,J,3]``, ``pose_mask [B,T]`` and ``joint_mask [B,T,J]`` (torch tensors).

    ``joint_mask`` says which joints of a keyframe pose are targets: joints an image estimator
    only guessed, or that the user left free, are False and pull on nothing (the pose loss
    averages over the joints left in; the encoders see zeros there). It defaults to every
    joint; it only matters on keyframe frames.

    Joint paths (optional, ``[B,T,J,3]`` targets with ``[B,T,J]`` masks): ``world_path`` puts
    any joint at a world position (a foot on a stepping stone), ``body_path`` relative to the
    pelvis and its heading (x left, y up from the pelvis, z forward: a wrist drawing a circle in
    front of the chest while walking); the pelvis cannot have a body path. Motion Optimization
    counts them with the trajectory (``L_traj`` is the mean over every path target)."""

    traj: torch.Tensor
    traj_mask: torch.Tensor
    poses: torch.Tensor
    pose_mask: torch.Tensor
    joint_mask: torch.Tensor | None = None
    world_path: torch.Tensor | None = None
    world_path_mask: torch.Tensor | None = None
    body_path: torch.Tensor | None = None
    body_path_mask: torch.Tensor | None = None
    facing: torch.Tensor | None = None  # [B, T] headings (radians about +Y, 0 faces +Z) ...
    facing_mask: torch.Tensor | None = None  # ... [B, T] at these frames

    def __post_init__(self) -> None:
        b, t = self.traj_mask.shape
        j = self.poses.shape[2] if self.poses.ndim == 4 else -1
        if self.joint_mask is None:
            self.joint_mask = torch.ones(b, t, max(j, 0), dtype=torch.bool, device=self.poses.device)
        checks = [
            ("traj", self.traj, (b, t, 3)),
            ("pose_mask", self.pose_mask, (b, t)),
            ("poses", self.poses, (b, t, j, 3)),
            ("joint_mask", self.joint_mask, (b, t, j)),
        ]
        for kind in ("world_path", "body_path"):
            target, mask = getattr(self, kind), getattr(self, f"{kind}_mask")
            if (target is None) != (mask is None):
                raise ShapeError(f"controls.{kind} and controls.{kind}_mask: give both or neither")
            if target is not None:
                checks += [(kind, target, (b, t, j, 3)), (f"{kind}_mask", mask, (b, t, j))]
                setattr(self, f"{kind}_mask", mask.bool())
        if (self.facing is None) != (self.facing_mask is None):
            raise ShapeError("controls.facing and controls.facing_mask: give both or neither")
        if self.facing is not None:
            checks += [("facing", self.facing, (b, t)), ("facing_mask", self.facing_mask, (b, t))]
            self.facing_mask = self.facing_mask.bool()
        for name, arr, shape in checks:
            if tuple(arr.shape) != shape:
                raise ShapeError(f"controls.{name}: expected {list(shape)}, got {list(arr.shape)}")
        self.traj_mask = self.traj_mask.bool()
        self.pose_mask = self.pose_mask.bool()
        self.joint_mask = self.joint_mask.bool()
        if bool((self.pose_mask & ~self.joint_mask[..., 0]).any()):
            raise SpecError("controls.joint_mask: the pelvis of a keyframe cannot be left out (Align places the pose by it)")
        if self.body_path_mask is not None and bool(self.body_path_mask[..., 0].any()):
            raise SpecError("controls.body_path: the pelvis cannot have a body-relative path (the body frame is the pelvis's)")
        seen = self.pose_mask[..., None] & self.joint_mask
        for name, arr, mask in (("traj", self.traj, self.traj_mask), ("poses", self.poses, seen),
                                ("world_path", self.world_path, self.world_path_mask),
                                ("body_path", self.body_path, self.body_path_mask),
                                ("facing", self.facing, self.facing_mask)):  # fmt: skip
            if arr is not None and not torch.isfinite(arr[mask]).all():
                raise SpecError(f"controls.{name}: NaN or infinity at a controlled frame")

    @property
    def has_paths(self) -> bool:
        """Whether any joint-path target is set."""
        return any(m is not None and bool(m.any()) for m in (self.world_path_mask, self.body_path_mask))

    @property
    def path_frames(self) -> torch.Tensor:
        """``[B, T]`` frames with a joint-path target (world or body frame)."""
        out = torch.zeros_like(self.traj_mask)
        for m in (self.world_path_mask, self.body_path_mask):
            if m is not None:
                out = out | m.any(dim=-1)
        return out

    def leg_path_frames(self, leg_joints: tuple[int, ...]) -> torch.Tensor:
        """``[B, T]`` frames where a joint of ``leg_joints`` has a joint-path target: frames foot
        clean-up must leave alone, as it does keyframes."""
        out = torch.zeros_like(self.traj_mask)
        for m in (self.world_path_mask, self.body_path_mask):
            if m is not None:
                out = out | m[..., list(leg_joints)].any(dim=-1)
        return out

    def path_arrays(self) -> dict[str, torch.Tensor]:
        """The joint-path tensors that are set, by their field names (for the kernels)."""
        names = ("world_path", "world_path_mask", "body_path", "body_path_mask")
        return {n: getattr(self, n) for n in names if getattr(self, n) is not None}

    def finish_arrays(self) -> dict[str, torch.Tensor]:
        """The targets finishing meets on the finished motion beyond trajectory and keyframes:
        the joint paths and the facing headings that are set."""
        extra = {n: getattr(self, n) for n in ("facing", "facing_mask") if getattr(self, n) is not None}
        return {**self.path_arrays(), **extra}

    @property
    def batch(self) -> int:
        return int(self.traj_mask.shape[0])

    @property
    def frames(self) -> int:
        return int(self.traj_mask.shape[1])

    @property
    def pose_targets(self) -> torch.Tensor:
        """``[B, T, J]`` the joints that are keyframe targets: keyframe frames and joints in ``joint_mask``."""
        return self.pose_mask[..., None] & self.joint_mask

    def _arrays(self) -> tuple[torch.Tensor | None, ...]:
        return (self.traj, self.traj_mask, self.poses, self.pose_mask, self.joint_mask,
                self.world_path, self.world_path_mask, self.body_path, self.body_path_mask, self.facing, self.facing_mask)  # fmt: skip

    def _map(self, f) -> Controls:
        return Controls(*(None if x is None else f(x) for x in self._arrays()))

    def to(self, device: torch.device | str) -> Controls:
        return self._map(lambda x: x.to(device))

    def repeat(self, n: int) -> Controls:
        """Each element repeated ``n`` times along the batch (for CFG or several seeds)."""
        return self._map(lambda x: x.repeat_interleave(n, dim=0))

    def select(self, rows: list[int] | torch.Tensor) -> Controls:
        """The batch elements ``rows``."""
        return self._map(lambda x: x[rows])

    def without_traj(self) -> Controls:
        return replace(self, traj_mask=torch.zeros_like(self.traj_mask))

    def without_poses(self) -> Controls:
        return replace(self, pose_mask=torch.zeros_like(self.pose_mask))

    @classmethod
    def empty(cls, batch: int, frames: int, n_joints: int = 22) -> Controls:
        return cls(
            torch.zeros(batch, frames, 3),
            torch.zeros(batch, frames, dtype=torch.bool),
            torch.zeros(batch, frames, n_joints, 3),
            torch.zeros(batch, frames, dtype=torch.bool),
        )

    @classmethod
    def from_numpy(cls, traj, traj_mask, poses, pose_mask, joint_mask=None) -> Controls:
        """One sequence (``[T, ...]``) or a batch of numpy arrays; ``joint_mask`` optional."""
        arrays = [np.asarray(a) for a in (traj, traj_mask, poses, pose_mask)]
        jm = None if joint_mask is None else np.asarray(joint_mask)
        if arrays[1].ndim == 1:
            arrays = [a[None] for a in arrays]
            jm = None if jm is None else jm[None]
        return cls(
            torch.from_numpy(arrays[0].astype(np.float32)),
            torch.from_numpy(arrays[1].astype(bool)),
            torch.from_numpy(arrays[2].astype(np.float32)),
            torch.from_numpy(arrays[3].astype(bool)),
            None if jm is None else torch.from_numpy(jm.astype(bool)),
        )


def level_stride(level: str | int) -> int | None:
    """``N`` for a regular level ``"everyN"`` (frames 0, N, 2N, …: the in-betweening
    benchmarks' keyframe spacing), else ``None`` (frames drawn at random)."""
    text = str(level).strip()
    if not text.startswith("every"):
        return None
    try:
        n = int(text[5:])
    except ValueError:
        n = 0
    if n < 1:
        raise ValueError(f"sparsity level: expected 'everyN' with a whole N >= 1, got {level!r}")
    return n


def frames_for_level(level: str | int, length: int) -> int:
    """How many of ``length`` frames a sparsity level controls: ``"5"`` is five frames,
    ``"25%"`` a quarter of them (49 of 196, as the paper), ``"every10"`` every tenth frame
    from the first; at least one, at most all."""
    stride = level_stride(level)
    if stride is not None:
        return len(range(0, length, stride))
    text = str(level).strip()
    try:
        n = round(float(text[:-1]) / 100 * length) if text.endswith("%") else int(text)
    except ValueError:
        raise ValueError(f"sparsity level: expected a frame count like '5', a share like '25%' or 'every10', got {level!r}") from None
    return max(1, min(n, length))


def _choose_frames(length: int, count: int, total: int, generator: torch.Generator) -> torch.Tensor:
    mask = torch.zeros(total, dtype=torch.bool)
    idx = torch.randperm(length, generator=generator)[:count]
    mask[idx] = True
    return mask


def random_rotation_matrices(n: int, max_degrees: float, generator: torch.Generator) -> torch.Tensor:
    """``[n, 3, 3]`` rotations about uniformly random axes by angles uniform in ±max_degrees."""
    axis = torch.randn(n, 3, generator=generator)
    axis = axis / axis.norm(dim=-1, keepdim=True).clamp(min=1e-8)
    angle = (torch.rand(n, generator=generator) * 2 - 1) * math.radians(max_degrees)
    k = torch.zeros(n, 3, 3)
    k[:, 0, 1], k[:, 0, 2] = -axis[:, 2], axis[:, 1]
    k[:, 1, 0], k[:, 1, 2] = axis[:, 2], -axis[:, 0]
    k[:, 2, 0], k[:, 2, 1] = -axis[:, 1], axis[:, 0]
    s, c = torch.sin(angle)[:, None, None], torch.cos(angle)[:, None, None]
    return torch.eye(3).expand(n, 3, 3) + s * k + (1 - c) * (k @ k)


def rotate_poses(poses: torch.Tensor, rotations: torch.Tensor) -> torch.Tensor:
    """Rotate each pose ``[N, J, 3]`` about its own pelvis by ``rotations [N, 3, 3]``."""
    root = poses[:, :1]
    return (poses - root) @ rotations.transpose(1, 2) + root


def sample_training_controls(
    joints: torch.Tensor,
    lengths: torch.Tensor,
    cfg: ControlConfig,
    generator: torch.Generator,
    *,
    levels: tuple[str, ...] | None = None,
    rotate_degrees: float | None = None,
) -> Controls:
    """Controls drawn from real motions as the paper trains: trajectory frames and keyframe
    frames sampled independently along time, each at a sparsity drawn from ``levels``;
    keyframe poses get small random global rotations (``cfg.pose_rotation_deg``)."""
    levels = cfg.sparsity_levels if levels is None else levels
    rotate_degrees = cfg.pose_rotation_deg if rotate_degrees is None else rotate_degrees
    b, t, _, _ = joints.shape
    traj_mask = torch.zeros(b, t, dtype=torch.bool)
    pose_mask = torch.zeros(b, t, dtype=torch.bool)
    for i in range(b):
        n = int(lengths[i])
        lt = levels[int(torch.randint(len(levels), (1,), generator=generator))]
        lp = levels[int(torch.randint(len(levels), (1,), generator=generator))]
        traj_mask[i] = _choose_frames(n, frames_for_level(lt, n), t, generator)
        pose_mask[i] = _choose_frames(n, frames_for_level(lp, n), t, generator)
    poses = joints.clone()
    if rotate_degrees > 0:
        flat = poses.reshape(b * t, *poses.shape[2:])
        rot = random_rotation_matrices(b * t, rotate_degrees, generator)
        poses = rotate_poses(flat, rot).reshape(poses.shape)
    traj = joints[:, :, 0].clone()
    return Controls(
        traj * traj_mask[..., None],
        traj_mask,
        poses * pose_mask[..., None, None],
        pose_mask,
    )


def interpolate_path(points: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``points [B, T, 3]`` given where ``mask [B, T]`` is set → the path through them ``[B, T, 3]``
    (linear between given points, held before the first and after the last; zeros where none is
    given) and each frame's distance in frames to the nearest given point ``[B, T]`` (``T`` where
    none is)."""
    b, t = mask.shape
    frame = torch.arange(t, device=mask.device).expand(b, t)
    big = torch.full_like(frame, t)
    prev = torch.where(mask, frame, torch.full_like(frame, -1)).cummax(dim=1).values
    nxt = torch.where(mask, frame, big).flip(1).cummin(dim=1).values.flip(1)
    has_prev, has_next = prev >= 0, nxt < t
    lo = torch.where(has_prev, prev, torch.where(has_next, nxt, torch.zeros_like(frame)))
    hi = torch.where(has_next, nxt, lo)
    span = (hi - lo).clamp(min=1).to(points.dtype)
    w = ((frame - lo).to(points.dtype) / span).clamp(0, 1)[..., None]
    gather = lambda idx: torch.gather(points, 1, idx[..., None].expand(b, t, points.shape[-1]))  # noqa: E731
    path = gather(lo) * (1 - w) + gather(hi) * w
    gap = torch.minimum(torch.where(has_prev, frame - prev, big), torch.where(has_next, nxt - frame, big))
    any_point = mask.any(dim=1, keepdim=True)
    return path * any_point[..., None].to(points.dtype), gap


def encoder_inputs(
    controls: Controls, skeleton: Skeleton, cfg: ControlConfig, stats: tuple[torch.Tensor, torch.Tensor] | None = None
) -> dict[str, torch.Tensor]:
    """The ControlNet's inputs: per-frame ``traj_input [B,T,4]`` and ``pose_input [B,T,3J+1]``
    (dual mode) or ``hint_input [B,T,4J]`` (single mode), zero where a frame is uncontrolled;
    with ``cfg.feature_hint`` also ``feature_hint`` (``ikmo.control_hints``), which needs the
    model's feature ``stats`` (mean, std)."""
    scale = skeleton.units_per_metre * cfg.traj_scale
    tm = controls.traj_mask.to(controls.traj.dtype)[..., None]
    pm = controls.pose_mask.to(controls.poses.dtype)
    targets = controls.pose_targets  # joints left out of a keyframe read as zeros
    if cfg.mode == "dual":
        traj = torch.cat([controls.traj / scale * tm, tm], dim=-1)
        if cfg.traj_velocity:
            path, gap = interpolate_path(controls.traj * tm, controls.traj_mask)
            # metres per second over the encoder's scale; the gap in seconds, at most 1
            velocity = torch.diff(path, dim=1, append=path[:, -1:]) * skeleton.fps / scale
            seconds = (gap.to(traj.dtype) / skeleton.fps).clamp(max=1.0)[..., None]
            traj = torch.cat([traj, velocity, seconds], dim=-1)
        local = (controls.poses - controls.poses[:, :, :1]) / skeleton.units_per_metre
        local = local * targets[..., None].to(local.dtype)
        pose = torch.cat([local.flatten(2), pm[..., None]], dim=-1)
        inputs = {"traj_input": traj, "pose_input": pose}
        if cfg.feature_hint:
            if stats is None:
                raise ValueError("encoder_inputs: feature_hint needs the model's feature stats (mean, std)")
            from ikmo.control_hints import feature_hints

            inputs["feature_hint"] = feature_hints(controls, skeleton, *stats, path=cfg.hint_path)
        return inputs
    # Single mechanism: global positions of the pelvis (trajectory frames) and of the keyframe
    # joints, each with a per-joint validity flag.
    hint = controls.poses.clone()
    joint_mask = targets.clone()
    on_traj = controls.traj_mask
    hint[:, :, 0] = torch.where(on_traj[..., None], controls.traj, hint[:, :, 0])
    joint_mask[:, :, 0] |= on_traj
    valid = joint_mask.to(hint.dtype)[..., None]
    return {"hint_input": torch.cat([hint / scale * valid, valid], dim=-1).flatten(2)}
