"""Motion Optimization (stage 1 of IKMo): gradient steps on the posterior mean toward the
controls, where OmniControl applies its spatial guidance.

At each reverse step the posterior mean μ is moved ``n`` times by
``μ ← μ − τ · max(σ², σ²_min) · ∇_μ [α L_traj(μ) + (1 − α) L_pose(μ)]``, with the adaptive
α of the paper and the gradient from the Rust kernel on CPU (the torch twin elsewhere).
Late steps (original t < ``late_t``) get ``late_iters`` iterations instead of
``early_iters``; with a respaced chain each step covers ``stride = T/K`` original steps, so
iterations are scaled by the stride to keep the total guidance comparable.

The single-mechanism baseline (``objective="joints"``) uses OmniControl's loss instead: the
summed distance of the controlled joints to global targets (pelvis on trajectory frames,
every joint on keyframes), scaled by ``20 / max keyframes`` as OmniControl does.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch

from ikmo import kinematics
from ikmo.control import Controls
from ikmo.skeleton import Skeleton


@dataclass(frozen=True)
class GuidanceConfig:
    """Strength and schedule of Motion Optimization."""

    tau: float = 20.0
    min_variance: float = 0.01
    early_iters: int = 10
    late_iters: int = 500
    late_t: int = 10
    scale_with_stride: bool = True
    anneal_late: bool = True  # in late steps, shrink the step linearly to zero so the iterates settle
    density_scaled: bool = True  # every control pulls as hard however many there are (see density_scale)
    objective: str = "ikmo"  # "ikmo" (L_traj + L_pose with Align) or "joints" (OmniControl)
    backend: str = "auto"  # "auto", "rust" or "torch"

    def __post_init__(self) -> None:
        if self.objective not in ("ikmo", "joints"):
            raise ValueError(f"guidance objective: expected 'ikmo' or 'joints', got {self.objective!r}")
        if self.tau < 0 or self.early_iters < 0 or self.late_iters < 0:
            raise ValueError("guidance: tau and iteration counts must be non-negative")

    def to_dict(self) -> dict:
        return asdict(self)


class MotionOptimization:
    """Applies the configured guidance to posterior means; holds the controls of one batch."""

    def __init__(
        self,
        cfg: GuidanceConfig,
        controls: Controls,
        mean: torch.Tensor,
        std: torch.Tensor,
        skeleton: Skeleton,
    ) -> None:
        self.cfg = cfg
        self.controls = controls
        self.mean = mean.float()
        self.std = std.float()
        self.skeleton = skeleton
        self.last_losses: tuple[torch.Tensor, torch.Tensor] | None = None
        if cfg.objective == "joints":
            hint, mask = joint_targets(controls)
            self._hint, self._mask = hint, mask
            keyframes = mask.sum(dim=1).max(dim=-1).values.clamp(min=1)  # [B], as OmniControl
            self._scale = (20.0 / keyframes.float()).view(-1, 1, 1)

    def density_scale(self, feature_dim: int) -> torch.Tensor:
        """``[B, T, D]`` preconditioner for the objective's gradient. The paper's losses are
        means over the controlled frames, so one keyframe among 196 pulls 196x weaker than a
        single one and dense controls are barely followed. Local dims (everything a pose
        moves) are scaled by the number of pose keyframes; the root dims, whose effect on the
        pelvis path accumulates over the following frames, by ``N_traj / (controlled frames
        after this one)``: each velocity then moves by the mean error downstream, which keeps
        dense trajectories as well conditioned as sparse ones. One control: all ones."""
        if not hasattr(self, "_density"):
            c = self.controls
            tm = c.traj_mask.float()
            n_traj = tm.sum(dim=1, keepdim=True).clamp(min=1)  # [B, 1]
            after = tm.flip(1).cumsum(1).flip(1) - tm  # controlled frames strictly after each frame
            root = n_traj / after.clamp(min=1)  # [B, T]
            n_pose = c.pose_mask.float().sum(dim=1, keepdim=True).clamp(min=1)  # [B, 1]
            scale = n_pose[..., None].expand(-1, tm.shape[1], feature_dim).clone()
            scale[..., :3] = root[..., None]  # rotation and linear velocities accumulate
            scale[..., 3] = n_traj  # the root height acts on its own frame only
            self._density = scale
        return self._density

    def iterations(self, t: int, stride: int) -> int:
        n = self.cfg.late_iters if t < self.cfg.late_t else self.cfg.early_iters
        return n * stride if self.cfg.scale_with_stride else n

    def gradient(self, x: torch.Tensor) -> torch.Tensor:
        """``∇`` of the objective at normalised features ``x [B, T, D]``."""
        c = self.controls
        if self.cfg.objective == "ikmo":
            res = kinematics.guidance_grad(
                x, self.mean, self.std, c.traj, c.traj_mask, c.poses, c.pose_mask, self.skeleton, backend=self.cfg.backend
            )
            self.last_losses = (res.l_traj, res.l_pose)
            if self.cfg.density_scaled:
                return res.grad * self.density_scale(x.shape[-1]).to(res.grad.device, res.grad.dtype)
            return res.grad
        loss, grad = kinematics.joint_loss_grad(x, self.mean, self.std, self._hint, self._mask, self.skeleton, backend=self.cfg.backend)
        self.last_losses = (loss, torch.zeros_like(loss))
        return grad * self._scale

    def _use_rust(self, x: torch.Tensor) -> bool:
        if self.cfg.backend == "torch":
            return False
        from ikmo.kin import backend

        return x.device.type == "cpu" and backend() == "rust"

    def _rust_loop(self, mu: torch.Tensor, step: torch.Tensor, iters: int, anneal: bool = False) -> torch.Tensor:
        """The inner loop on numpy arrays with the raw kernel: controls converted once, no
        per-iteration validation or tensor round trips (thousands of iterations per sample)."""
        from ikmo import _kin

        if not hasattr(self, "_np"):
            c = self.controls
            self._np = {
                "mean": np.ascontiguousarray(self.mean.cpu().numpy(), dtype=np.float32),
                "std": np.ascontiguousarray(self.std.cpu().numpy(), dtype=np.float32),
                "traj": np.ascontiguousarray(c.traj.cpu().numpy(), dtype=np.float32),
                "traj_mask": c.traj_mask.cpu().numpy().astype(bool),
                "poses": np.ascontiguousarray(c.poses.cpu().numpy(), dtype=np.float32),
                "pose_mask": c.pose_mask.cpu().numpy().astype(bool),
            }
            if self.cfg.objective == "joints":
                self._np["hint"] = np.ascontiguousarray(self._hint.cpu().numpy(), dtype=np.float32)
                self._np["mask"] = self._mask.cpu().numpy().astype(bool)
                self._np["scale"] = self._scale.cpu().numpy().astype(np.float32)
            if self.cfg.objective == "ikmo" and self.cfg.density_scaled:
                self._np["density"] = np.ascontiguousarray(self.density_scale(mu.shape[-1]).cpu().numpy(), dtype=np.float32)
        a = self._np
        x = np.ascontiguousarray(mu.cpu().numpy(), dtype=np.float32)
        k = step.cpu().numpy().astype(np.float32)
        name = self.skeleton.name
        l_traj = l_pose = None
        for i in range(iters):
            ki = k * (1.0 - i / iters) if anneal else k
            if self.cfg.objective == "ikmo":
                l_traj, l_pose, _alpha, grad = _kin.guidance_loss_grad(
                    x, a["mean"], a["std"], a["traj"], a["traj_mask"], a["poses"], a["pose_mask"], name
                )
                if "density" in a:
                    grad *= a["density"]
            else:
                l_traj, grad = _kin.joint_loss_grad(x, a["mean"], a["std"], a["hint"], a["mask"], name)
                grad *= a["scale"]
                l_pose = np.zeros_like(l_traj)
            x -= ki * grad
        if l_traj is not None:
            self.last_losses = (torch.from_numpy(l_traj), torch.from_numpy(l_pose))
        return torch.from_numpy(x).to(mu.device, mu.dtype)

    @torch.no_grad()
    def __call__(self, mu: torch.Tensor, variance: torch.Tensor, t: int, stride: int = 1) -> torch.Tensor:
        """The guided posterior mean."""
        iters = self.iterations(t, stride)
        if self.cfg.tau == 0 or iters == 0:
            return mu
        step = self.cfg.tau * variance.clamp(min=self.cfg.min_variance).view(-1, 1, 1).to(mu.dtype)
        # The norm losses have unit-length gradients that never shrink near the target, so a
        # fixed step keeps circling it; annealing the late steps' step size lets them settle.
        anneal = self.cfg.anneal_late and t < self.cfg.late_t
        if self._use_rust(mu):
            return self._rust_loop(mu, step, iters, anneal)
        x = mu
        for i in range(iters):
            factor = 1.0 - i / iters if anneal else 1.0
            x = x - factor * step * self.gradient(x).to(mu.dtype)
        return x


def joint_targets(controls: Controls) -> tuple[torch.Tensor, torch.Tensor]:
    """Global per-joint targets for the single-mechanism baseline: the pelvis on trajectory
    frames, every joint on keyframes (the keyframe pose taken as global)."""
    j = controls.poses.shape[2]
    hint = controls.poses.clone()
    mask = controls.pose_mask[..., None].expand(-1, -1, j).clone()
    hint[:, :, 0] = torch.where(controls.traj_mask[..., None], controls.traj, hint[:, :, 0])
    mask[:, :, 0] |= controls.traj_mask
    return hint, mask
