"""Motion Optimization (stage 1 of IKMo): gradient steps on the posterior mean toward the
controls, where OmniControl applies its spatial guidance.

At each reverse step the posterior mean μ is moved ``n`` times by
``μ ← μ − τ · max(σ², σ²_min) · S(P ⊙ ∇_μ [α L_traj(μ) + (1 − α) L_pose(μ)])``, with the
adaptive α of the paper and the gradient from the Rust kernel on CPU (the torch twin
elsewhere). Four additions over the paper's plain step make it reach its targets without
breaking the motion:

* ``P`` (:meth:`MotionOptimization.preconditioner`): the losses are means, so each control's
  pull is scaled back up by the number of controls (:meth:`~MotionOptimization.density_scale`),
  and the root's rotational velocity is damped (a turn early on swings every later frame).
* ``S`` (``smooth_frames``): the frames between controls follow the nearest control on each
  side (linear interpolation, damped by a Gaussian of the distance), so a keyframe bends the
  motion toward it instead of making that one frame pop.
* The schedule: each original step t ≥ ``late_t`` counts ``early_iters`` iterations and a
  step of a respaced chain runs those of all the original steps it spans. The late block
  (original t < ``late_t``, ``late_iters`` each) is run in one go, annealed, on the step that
  lands on t = 0, and the last step (t = 0, after the last denoiser call) is a refinement of
  ``final_iters`` iterations at the floor step ``τσ²_min``, annealed to zero. Every sampler
  therefore ends the same way: one late block, one denoiser call, one refinement. Spreading
  the late block over the full chain's last nine steps instead let the denoiser calls between
  them pull the motion back, and left 1000 steps 21–24 % less accurate than 100. σ² is the
  posterior variance of a reverse step of at least ``variance_stride`` original steps, so the
  full chain's noisy start is guided as hard as a respaced chain's.
* Retries: a sequence that still misses a target by more than ``retry_distance`` after the
  refinement runs it again (``retry_rounds``); the others are left as they are.

The single-mechanism baseline (``objective="joints"``) uses OmniControl's loss instead: the
summed distance of the controlled joints to global targets (pelvis on trajectory frames,
every joint on keyframes), scaled by ``20 / max keyframes`` as OmniControl does.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np
import torch

from ikmo import kinematics
from ikmo.control import Controls
from ikmo.skeleton import Skeleton


@dataclass(frozen=True)
class GuidanceConfig:
    """Strength and schedule of Motion Optimization."""

    tau: float = 20.0
    min_variance: float = 0.1  # the late steps' step τσ²_min: enough for the refinement to reach its targets
    early_iters: int = 10
    late_iters: int = 500
    late_t: int = 10
    final_iters: int = 5000  # the last step (t = 0): a refinement after the last denoiser call
    # At most this many early iterations per sampler step (None: all those of the original
    # steps it spans). At a fixed step size the descent settles within 100-200 iterations and
    # then circles its targets, so a few-step chain's 1 250 per step are mostly spent circling.
    early_cap: int | None = None
    # Sequences that still miss a target by more than ``retry_distance`` metres after the
    # refinement (a pelvis off its trajectory point, or a keyframe's mean joint error) run it
    # again, up to ``retry_rounds`` times. The descent is slow, not stuck, where early frames
    # are far off: one held-out motion of the 1000-step chain kept a 2.1 m miss after 5 000
    # iterations and met it after 20 000. The README's circle with a real keyframe at frame 60
    # (seed 0) kept 2.45 m after the refinement, 0.56 m after 3 rounds and 0.30 m after 6 (each
    # ≈ 0.25 s); the finishing stage puts the pelvis on the rest (``ikmo.finish.pin_pelvis``).
    retry_rounds: int = 6
    retry_distance: float = 0.05
    # The step's σ² is the posterior variance of a reverse step spanning at least this many
    # original steps (DiffusionScheduler.guidance_variance): the same strength for 100 and 1000
    # sampler steps, where the full chain's tiny per-step variances guided its noisy start weakly.
    variance_stride: int = 10
    # Extra factor on the root's rotational velocity: its steps turn every later frame, so full
    # steps overshoot. 0.1 kept the body from turning along a curved path: on the README's circle
    # it faced 55° off the direction of travel on average (crab-walking), at 0.5 18°.
    rotation_scale: float = 0.5
    smooth_frames: float = 3.0  # spread each update over neighbouring frames (Gaussian σ, frames; 0: off)
    objective: str = "ikmo"  # "ikmo" (L_traj + L_pose with Align) or "joints" (OmniControl)
    backend: str = "auto"  # "auto", "rust" or "torch"

    def __post_init__(self) -> None:
        if self.objective not in ("ikmo", "joints"):
            raise ValueError(f"guidance objective: expected 'ikmo' or 'joints', got {self.objective!r}")
        if not (math.isfinite(self.rotation_scale) and self.rotation_scale >= 0):
            raise ValueError(f"guidance rotation_scale: expected a finite factor >= 0, got {self.rotation_scale}")
        if not (math.isfinite(self.smooth_frames) and self.smooth_frames >= 0):
            raise ValueError(f"guidance smooth_frames: expected a finite width >= 0 (frames), got {self.smooth_frames}")
        if self.variance_stride < 1:
            raise ValueError(f"guidance variance_stride: expected at least 1 original step, got {self.variance_stride}")
        if self.early_cap is not None and self.early_cap < 0:
            raise ValueError(f"guidance early_cap: expected None or a count >= 0, got {self.early_cap}")
        if self.tau < 0 or self.early_iters < 0 or self.late_iters < 0 or self.final_iters < 0 or self.retry_rounds < 0:
            raise ValueError("guidance: tau and iteration counts must be non-negative")
        if not (math.isfinite(self.retry_distance) and self.retry_distance > 0):
            raise ValueError(f"guidance retry_distance: expected a distance > 0 (m), got {self.retry_distance}")

    def to_dict(self) -> dict:
        return asdict(self)


def parse_overrides(items: list[str] | tuple[str, ...]) -> dict[str, object]:
    """``["final_iters=1000", "tau=10"]`` → ``{"final_iters": 1000, "tau": 10.0}``, each value
    cast to its :class:`GuidanceConfig` field's type and the whole checked by building a config:
    a command line's ``--guidance KEY=VALUE`` gets a clear error for an unknown key or a value of
    the wrong kind instead of a silently ignored setting."""
    kinds = {f.name: f.type for f in fields(GuidanceConfig)}
    out: dict[str, object] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key, raw = key.strip(), raw.strip()
        if not sep or key not in kinds:
            raise ValueError(f"--guidance {item!r}: expected KEY=VALUE with KEY one of {', '.join(kinds)}")
        kind = str(kinds[key])
        try:
            if raw.lower() == "none" and "None" in kind:
                out[key] = None
            elif kind.startswith("int"):
                out[key] = int(raw)
            elif kind.startswith("float"):
                out[key] = float(raw)
            else:
                out[key] = raw
        except ValueError:
            raise ValueError(f"--guidance {item!r}: {key} expects {kind}, got {raw!r}") from None
    GuidanceConfig(**out)  # the config's own range checks
    return out


#: Feature dims ``0:3`` of both layouts: the root's rotational and linear (x/z) velocity;
#: dim 3 is the root height, then the joint positions (``Skeleton.slices``; the Rust loop's
#: ``ROOT_VELOCITY_DIMS``).
ROOT_VELOCITY_DIMS = 3
ROOT_HEIGHT_DIM = ROOT_VELOCITY_DIMS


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
        # Per-joint keyframes: None when every joint of every keyframe counts, so both backends
        # keep their plain (faster, bit-identical) all-joints path.
        self.joint_mask = None if bool(controls.joint_mask.all()) else controls.joint_mask
        self.paths = controls.path_arrays() if controls.has_paths else None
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
            # Joint paths share L_traj's mean with the pelvis points: count them all, and the
            # world-frame ones (which the root's velocities move) for the frames after.
            world = tm.clone()
            if c.world_path_mask is not None:
                world = world + c.world_path_mask.float().sum(-1)
            n_all = world.sum(dim=1, keepdim=True)
            if c.body_path_mask is not None:
                n_all = n_all + c.body_path_mask.float().sum(dim=(1, 2))[:, None]
            n_all = n_all.clamp(min=1)  # [B, 1]
            after = world.flip(1).cumsum(1).flip(1) - world  # path targets strictly after each frame
            root = n_all / after.clamp(min=1)  # [B, T]
            n_pose = c.pose_mask.float().sum(dim=1, keepdim=True).clamp(min=1)  # [B, 1]
            scale = n_pose[..., None].expand(-1, tm.shape[1], feature_dim).clone()
            on_path = c.path_frames & ~c.pose_mask  # joints moved by path targets, not by a keyframe
            scale = torch.where(on_path[..., None], n_all[..., None].expand_as(scale), scale)
            scale[..., :ROOT_VELOCITY_DIMS] = root[..., None]  # rotation and linear velocities accumulate
            scale[..., ROOT_HEIGHT_DIM] = n_all  # the root height acts on its own frame only
            self._density = scale
        return self._density

    def preconditioner(self, feature_dim: int) -> torch.Tensor | None:
        """The diagonal ``[B, T, D]`` the gradient is multiplied by: :meth:`density_scale`,
        with the root's rotational velocity damped by ``rotation_scale`` (a turn early in the
        motion swings every later frame, so full steps there overshoot); None when it is all
        ones."""
        if not hasattr(self, "_precondition"):
            p = self.density_scale(feature_dim).clone()
            p[..., 0] *= self.cfg.rotation_scale
            self._precondition = None if bool(torch.all(p == 1)) else p
        return self._precondition

    def iterations(self, t: int, t_next: int | None = None) -> int:
        """Inner iterations of the reverse step from ``t`` to ``t_next`` (the next timestep
        on the sampler's schedule, -1 after the last; default ``t - 1``, the full chain).
        The last step (``t = 0``) is the refinement after the last denoiser call:
        ``final_iters``. Any other step runs ``early_iters`` for every original step ≥
        ``late_t`` it stands for (``t_next+1 .. t``), and the step that lands on t = 0 adds the
        whole late block, ``late_iters`` for each original t < ``late_t``: every sampler gets
        the same iterations in the same places."""
        cfg = self.cfg
        if t == 0:
            return cfg.final_iters
        lo = max(t if t_next is None else t_next + 1, 1)  # the original steps lo..t
        late = max(cfg.late_t - 1, 0)  # the original steps 1..late are the late block
        early = max(0, t - max(lo, late + 1) + 1) * cfg.early_iters
        if cfg.early_cap is not None:
            early = min(early, cfg.early_cap)
        return early + (late * cfg.late_iters if lo == 1 else 0)

    def annealed(self, t: int, t_next: int | None = None) -> bool:
        """Whether the step's size shrinks linearly to zero over its iterations, so the iterates
        settle: the steps that hold the late block or the refinement (see :meth:`iterations`)."""
        return t == 0 or (t - 1 if t_next is None else t_next) <= 0

    def gradient(self, x: torch.Tensor) -> torch.Tensor:
        """``∇`` of the objective at normalised features ``x [B, T, D]``."""
        c = self.controls
        if self.cfg.objective == "ikmo":
            res = kinematics.guidance_grad(
                x, self.mean, self.std, c.traj, c.traj_mask, c.poses, c.pose_mask, self.skeleton, backend=self.cfg.backend,
                joint_mask=self.joint_mask, paths=self.paths,
            )  # fmt: skip
            self.last_losses = (res.l_traj, res.l_pose)
            p = self.preconditioner(x.shape[-1])
            return res.grad if p is None else res.grad * p.to(res.grad.device, res.grad.dtype)
        loss, grad = kinematics.joint_loss_grad(x, self.mean, self.std, self._hint, self._mask, self.skeleton, backend=self.cfg.backend)
        self.last_losses = (loss, torch.zeros_like(loss))
        return grad * self._scale

    def _use_rust(self, x: torch.Tensor) -> bool:
        if self.cfg.backend == "torch":
            return False
        return x.device.type == "cpu" and kinematics.backend() == "rust"

    def _rust_loop(self, mu: torch.Tensor, step: torch.Tensor, iters: int, anneal: bool = False) -> torch.Tensor:
        """The whole inner loop in one Rust call (``ikmo_kin::descend``): controls converted
        once, each sequence optimised on its own thread in cache, only the position dims
        touched (thousands of iterations per sample)."""
        if not hasattr(self, "_np"):
            c = self.controls
            self._np = {
                "mean": np.ascontiguousarray(self.mean.cpu().numpy(), dtype=np.float32),
                "std": np.ascontiguousarray(self.std.cpu().numpy(), dtype=np.float32),
                "traj": np.ascontiguousarray(c.traj.cpu().numpy(), dtype=np.float32),
                "traj_mask": c.traj_mask.cpu().numpy().astype(bool),
                "poses": np.ascontiguousarray(c.poses.cpu().numpy(), dtype=np.float32),
                "pose_mask": c.pose_mask.cpu().numpy().astype(bool),
                "joint_mask": None if self.joint_mask is None else self.joint_mask.cpu().numpy().astype(bool),
                "paths": None if self.paths is None else {k: v.cpu().numpy() for k, v in self.paths.items()},
                "precondition": None,
            }
            if self.cfg.objective == "joints":
                self._np["hint"] = np.ascontiguousarray(self._hint.cpu().numpy(), dtype=np.float32)
                self._np["mask"] = self._mask.cpu().numpy().astype(bool)
                self._np["scale"] = self._scale.reshape(-1).cpu().numpy().astype(np.float32)
            p = self.preconditioner(mu.shape[-1]) if self.cfg.objective == "ikmo" else None
            if p is not None:
                self._np["precondition"] = np.ascontiguousarray(p.cpu().numpy(), dtype=np.float32)
        a = self._np
        x = np.array(mu.cpu().numpy(), dtype=np.float32, order="C", copy=True)
        k = np.ascontiguousarray(step.reshape(-1).cpu().numpy(), dtype=np.float32)
        name = self.skeleton.name
        if self.cfg.objective == "ikmo":
            l_traj, l_pose = kinematics.guidance_descend(
                x, a["mean"], a["std"], a["traj"], a["traj_mask"], a["poses"], a["pose_mask"], name, k, a["precondition"], iters, anneal,
                self.cfg.smooth_frames, joint_mask=a["joint_mask"], paths=a["paths"],
            )  # fmt: skip
        else:
            # OmniControl's per-sequence scale multiplies the gradient, so it folds into the step.
            l_traj = kinematics.joint_descend(x, a["mean"], a["std"], a["hint"], a["mask"], name, k * a["scale"], iters, anneal, self.cfg.smooth_frames)
            l_pose = np.zeros_like(l_traj)
        if iters > 0:
            self.last_losses = (torch.from_numpy(l_traj), torch.from_numpy(l_pose))
        return torch.from_numpy(x).to(mu.device, mu.dtype)

    @torch.no_grad()
    def __call__(self, mu: torch.Tensor, variance: torch.Tensor, t: int, t_next: int | None = None) -> torch.Tensor:
        """The guided posterior mean of the reverse step from ``t`` to ``t_next``."""
        iters = self.iterations(t, t_next)
        if self.cfg.tau == 0 or iters == 0:
            return mu
        step = self.cfg.tau * variance.clamp(min=self.cfg.min_variance).view(-1, 1, 1).to(mu.dtype)
        # The norm losses have unit-length gradients that never shrink near the target, so a
        # fixed step keeps circling it; annealing the late block's step size lets it settle.
        anneal = self.annealed(t, t_next)
        x = self._descend(mu, step, iters, anneal)
        if t == 0:
            x = self._retry_misses(x, step, iters, anneal)
        return x

    def _descend(self, mu: torch.Tensor, step: torch.Tensor, iters: int, anneal: bool) -> torch.Tensor:
        if self._use_rust(mu):
            return self._rust_loop(mu, step, iters, anneal)
        x = mu
        for i in range(iters):
            factor = 1.0 - i / iters if anneal else 1.0
            x = x - factor * step * self.smoothed(self.gradient(x).to(mu.dtype))
        return x

    def worst_miss(self, x: torch.Tensor) -> torch.Tensor:
        """``[B]`` metres: the largest distance of a controlled pelvis from its trajectory point
        or of a keyframe's joints (mean over the joints it keeps, after Align) from the pose; 0
        without controls."""
        c = self.controls
        joints = kinematics.recover_from_ric(x.float() * self.std.to(x.device) + self.mean.to(x.device), self.skeleton)
        if self.cfg.objective == "joints":  # OmniControl's global targets: the worst mean joint distance of a frame
            mask = self._mask.to(joints.device)
            dist = (joints - self._hint.to(joints.device)).norm(dim=-1) * mask
            per_frame = dist.sum(dim=-1) / mask.sum(dim=-1).clamp(min=1)
            return (per_frame / self.skeleton.units_per_metre).amax(dim=-1)
        traj_err, pose_err = kinematics.control_distances(
            joints, c.traj, c.traj_mask, c.poses, c.pose_mask, self.skeleton, self.joint_mask
        )
        worst = torch.maximum((traj_err * c.traj_mask).amax(dim=-1), (pose_err * c.pose_mask).amax(dim=-1))
        if self.paths is not None:
            worst = torch.maximum(worst, path_errors(x.float() * self.std.to(x.device) + self.mean.to(x.device), joints,
                                                     c, self.skeleton).amax(dim=(-1, -2)))  # fmt: skip
        return worst

    def _retry_misses(self, x: torch.Tensor, step: torch.Tensor, iters: int, anneal: bool) -> torch.Tensor:
        """Re-runs the refinement on the sequences whose :meth:`worst_miss` is still above
        ``retry_distance``, up to ``retry_rounds`` times; the others are left as they are."""
        step = step.expand(x.shape[0], 1, 1)
        for _ in range(self.cfg.retry_rounds):
            missing = torch.nonzero(self.worst_miss(x) > self.cfg.retry_distance).flatten()
            if missing.numel() == 0:
                break
            rows = missing.tolist()
            sub = MotionOptimization(self.cfg, self.controls.select(rows), self.mean, self.std, self.skeleton)
            x = x.clone()
            x[missing] = sub._descend(x[missing], step[missing], iters, anneal)
        return x

    def smoothed(self, update: torch.Tensor) -> torch.Tensor:
        """The update spread over neighbouring frames (the torch twin of the Rust kernel's
        ``TemporalSmoothing``). The frames ``m`` whose controls move those dims (any control
        for the root height, keyframes for the joint positions) keep their own update; every
        other frame ``t`` follows the nearest marked frame on each side within 3σ
        (σ = ``smooth_frames``), ``a < t < b``:
        ``w(t−a)·(b−t)/(b−a)·u(a) + w(b−t)·(t−a)/(b−a)·u(b)`` with ``w(d) = exp(−d²/2σ²)``, or
        ``w(d)·u`` of the one side in reach. A lone keyframe keeps its full update and its
        neighbours follow, so the motion bends toward it instead of popping at one frame;
        between close keyframes the update is interpolated linearly, so the frames next to a
        keyframe move almost as it does (a Gaussian average over all keyframes in reach gave
        them the mean of several and left a kink at each keyframe). The root velocities are
        left as they are: their gradient already sums the errors of every later frame."""
        sigma = self.cfg.smooth_frames
        if sigma <= 0:
            return update
        if not hasattr(self, "_smooth"):
            if self.cfg.objective == "joints":
                controlled, keyframes = self._mask.any(dim=-1), self._mask[..., 1:].any(dim=-1)
            else:
                c = self.controls
                # Frames with a joint-path target move their joints as keyframes do.
                controlled, keyframes = c.traj_mask | c.pose_mask | c.path_frames, c.pose_mask | c.path_frames
            radius = math.ceil(3 * sigma)
            self._smooth = tuple(nearest_sources(m.to(update.device), radius, sigma) for m in (controlled, keyframes))
        vel, height = update[..., :ROOT_VELOCITY_DIMS], update[..., ROOT_HEIGHT_DIM : ROOT_HEIGHT_DIM + 1]
        local = update[..., ROOT_HEIGHT_DIM + 1 :]
        return torch.cat([vel, interpolate_sources(height, *self._smooth[0]), interpolate_sources(local, *self._smooth[1])], dim=-1)


def nearest_sources(marked: torch.Tensor, radius: int, sigma: float) -> tuple[torch.Tensor, ...]:
    """For ``marked [B, T]``: per frame the two source frames and weights of
    :meth:`MotionOptimization.smoothed` (``[B, T, 1]`` each; a marked frame is its own source)."""
    b, t = marked.shape
    frame = torch.arange(t, device=marked.device).expand(b, t)
    before = torch.where(marked, frame, torch.full_like(frame, -1)).cummax(dim=1).values
    after = torch.where(marked, frame, torch.full_like(frame, 2 * t)).flip(1).cummin(dim=1).values.flip(1)
    da, db = (frame - before).float(), (after - frame).float()
    has_a, has_b = (before >= 0) & (da <= radius), (after < t) & (db <= radius)

    def w(d: torch.Tensor) -> torch.Tensor:
        return torch.exp(-(d * d) / (2 * sigma * sigma))

    span = (da + db).clamp(min=1)
    wa = torch.where(has_a & has_b, w(da) * db / span, torch.where(has_a, w(da), 0.0))
    wb = torch.where(has_a & has_b, w(db) * da / span, torch.where(has_b, w(db), 0.0))
    wa = torch.where(marked, 1.0, wa)
    wb = torch.where(marked, 0.0, wb)
    ia, ib = before.clamp(0, t - 1), after.clamp(0, t - 1)
    return ia[..., None], wa[..., None], ib[..., None], wb[..., None]


def interpolate_sources(u: torch.Tensor, ia: torch.Tensor, wa: torch.Tensor, ib: torch.Tensor, wb: torch.Tensor) -> torch.Tensor:
    """``wa·u[ia] + wb·u[ib]`` along time for ``u [B, T, D]``."""
    d = u.shape[-1]
    ua = torch.gather(u, 1, ia.expand(-1, -1, d))
    ub = torch.gather(u, 1, ib.expand(-1, -1, d))
    return (wa.to(u.dtype) * ua + wb.to(u.dtype) * ub).to(u.dtype)


def joint_targets(controls: Controls) -> tuple[torch.Tensor, torch.Tensor]:
    """Global per-joint targets for the single-mechanism baseline: the pelvis on trajectory
    frames, the kept joints (``joint_mask``) on keyframes. OmniControl takes a keyframe pose as
    global; where its frame also has a trajectory point the pose is first moved onto it, as
    Align would (a pose from a spec or an image stands anywhere; a real motion's pose is there
    already, so the paper's protocol is unchanged)."""
    on_traj = (controls.traj_mask & controls.pose_mask)[..., None, None]
    placed = controls.poses + (controls.traj - controls.poses[:, :, 0])[:, :, None]
    hint = torch.where(on_traj, placed, controls.poses)
    mask = controls.pose_targets.clone()
    hint[:, :, 0] = torch.where(controls.traj_mask[..., None], controls.traj, hint[:, :, 0])
    mask[:, :, 0] |= controls.traj_mask
    return hint, mask


def path_errors(features: torch.Tensor, joints: torch.Tensor, controls: Controls, skeleton: Skeleton) -> torch.Tensor:
    """``[B, T, J]`` metres of each joint from its joint-path targets (world or body frame;
    the larger where both are set), 0 where there is none."""
    out = torch.zeros(joints.shape[:-1], dtype=joints.dtype, device=joints.device)
    unit = skeleton.units_per_metre
    for target, mask, positions in (
        (controls.world_path, controls.world_path_mask, lambda: joints),
        (controls.body_path, controls.body_path_mask, lambda: kinematics.body_positions(features, skeleton)),
    ):
        if target is None:
            continue
        m = mask.to(joints.device)
        dist = ((positions() - target.to(joints.device, joints.dtype)).norm(dim=-1) / unit) * m
        out = torch.maximum(out, torch.where(m, dist, torch.zeros_like(dist)))
    return out
