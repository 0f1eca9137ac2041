"""Generation: text + controls → the finished motion, composing the denoiser, the Motion
ControlNet, the reverse-process scheduler, Motion Optimization, foot planting and the finishing
steps of :mod:`ikmo.finish` (diffusers-style: the pipeline only composes; the scheduler never
calls the model, the guidance never reads files). What :meth:`IKMoPipeline.generate` returns is
what ``ikmo generate`` writes; the sampler's own output comes with it for evaluation."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from tqdm.auto import tqdm

from ikmo import kinematics
from ikmo.control import Controls, encoder_inputs
from ikmo.diffusion import (
    DiffusionScheduler,
    FootPlantConfig,
    GuidanceConfig,
    MotionOptimization,
    NoiseSchedule,
    plant_feet,
)
from ikmo.errors import CheckpointError, ShapeError
from ikmo.finish import LEG_JOINTS, FinishOptions, finish_motion
from ikmo.model.checkpoint import Checkpoint
from ikmo.paths import assets_dir
from ikmo.schedules import DEFAULT_SCHEDULE, SCHEDULES, get_schedule
from ikmo.smoothing import SMOOTHING, check_strength
from ikmo.text import TextEncoder, load_text_encoder

if TYPE_CHECKING:
    from ikmo.motion_file import MotionFile
    from ikmo.spec import MotionSpec

DEFAULT_CHECKPOINT = "default"


def default_checkpoint_path() -> Path:
    """The checkpoint shipped inside the package."""
    return assets_dir() / DEFAULT_CHECKPOINT


@dataclass
class GenerationOptions:
    """Sampling and finishing settings of one call."""

    steps: int | None = SCHEDULES[DEFAULT_SCHEDULE].steps  # None: all training steps (plain DDPM)
    guidance_scale: float = 2.5  # classifier-free guidance on the text
    # Classifier-free guidance on the steps with t >= this only; the steps below run the
    # conditional pass alone, half the network's work (the default schedule's, ikmo.schedules).
    cfg_min_t: int = SCHEDULES[DEFAULT_SCHEDULE].cfg_min_t
    eta: float = 1.0  # 1: DDPM posteriors on the respaced chain; 0: deterministic DDIM
    use_controlnet: bool = True
    # The default schedule's Motion Optimization (ikmo.schedules); None: off.
    optimization: GuidanceConfig | None = field(default_factory=lambda: get_schedule(None).guidance_config())
    # The guidance objective: None takes the checkpoint's own ("joints", OmniControl's, for a
    # single-mechanism ControlNet; "ikmo" otherwise); a name overrides it for a study.
    objective: str | None = None
    foot_plant: FootPlantConfig | None = field(default_factory=FootPlantConfig)  # the sampler's last stage; None: off
    foot_cleanup: bool = True  # finishing: pin grounded feet by two-bone IK (HumanML3D)
    smoothing: float = SMOOTHING  # finishing: λ of the jitter removal (ikmo.smoothing) and the legs' smoothing; 0: off
    seed: int = 0  # sample i draws its noise from its own generator seeded seed + i ...
    seeds: Sequence[int] | None = None  # ... unless the seeds are given, one per sample
    progress: bool = True  # a tqdm bar on stderr
    # Called after each sampler step with (steps done, steps in all): ``ikmo serve``'s progress.
    callback: Callable[[int, int], None] | None = None

    def __post_init__(self) -> None:
        check_strength(self.smoothing, "smoothing")  # before sampling, not after it

    def sample_seeds(self, batch: int) -> list[int]:
        """The seed of each of ``batch`` samples."""
        if self.seeds is None:
            return [self.seed + i for i in range(batch)]
        seeds = [int(s) for s in self.seeds]
        if len(seeds) != batch:
            raise ShapeError(f"seeds: expected {batch} values (one per sample), got {len(seeds)}")
        return seeds


@dataclass
class Generation:
    """Generated motions, padded to the longest: the finished ``features [B,T,D]``
    (de-normalised) and ``joints [B,T,J,3]`` that a user receives, the sampler's own
    ``raw_features`` / ``raw_joints`` before finishing, each sample's length and seed."""

    features: np.ndarray
    joints: np.ndarray
    lengths: list[int]
    seeds: list[int]
    raw_features: np.ndarray
    raw_joints: np.ndarray
    normalized: torch.Tensor  # the sampler's normalised output


class IKMoPipeline:
    """Holds a checkpoint and its text encoder; call :meth:`generate`."""

    def __init__(self, checkpoint: Checkpoint, text_encoder: TextEncoder | None = None, device: str = "cpu") -> None:
        self.ckpt = checkpoint
        self.device = torch.device(device)
        self.denoiser = checkpoint.denoiser.to(self.device).eval()
        self.controlnet = checkpoint.controlnet.to(self.device).eval() if checkpoint.controlnet is not None else None
        self.mean = checkpoint.mean.to(self.device)
        self.std = checkpoint.std.to(self.device)
        self.skeleton = checkpoint.skeleton
        cfg = checkpoint.model_cfg
        self.text_encoder = text_encoder or load_text_encoder(cfg.text_encoder)
        if self.text_encoder.dim != cfg.text_dim:
            raise CheckpointError(
                f"text encoder {self.text_encoder.name!r} gives {self.text_encoder.dim}-d embeddings; "
                f"the checkpoint expects {cfg.text_dim}-d ({cfg.text_encoder})"
            )
        self.schedule = NoiseSchedule.named(cfg.noise_schedule, cfg.diffusion_steps)

    @classmethod
    def from_pretrained(cls, path: str | Path | None = None, *, variant: str | None = None, **kwargs: Any) -> IKMoPipeline:
        """Load ``path`` (a checkpoint folder), or the shipped default model, with the
        ControlNet ``variant`` stored beside it (e.g. ``"single"``) if given."""
        path = Path(path) if path is not None else default_checkpoint_path()
        return cls(Checkpoint.load(path, variant=variant), **kwargs)

    @property
    def objective(self) -> str:
        """The guidance objective this checkpoint's ControlNet was built for."""
        control = self.ckpt.control_cfg
        return "joints" if control is not None and control.mode == "single" else "ikmo"

    def guidance_config(self, opts: GenerationOptions) -> GuidanceConfig | None:
        """``opts.optimization`` with the objective resolved (``opts.objective``, else the checkpoint's)."""
        if opts.optimization is None:
            return None
        return replace(opts.optimization, objective=opts.objective or self.objective)

    def predict_x0(
        self,
        x_t: torch.Tensor,
        t: int,
        text: torch.Tensor,
        frame_mask: torch.Tensor,
        control_inputs: dict[str, torch.Tensor] | None,
        guidance_scale: float,
    ) -> torch.Tensor:
        """The denoiser's x0 with classifier-free guidance (conditional and unconditional
        halves in one batch; controls stay on in both, only the text is dropped). The networks
        run under ``inference_mode`` (15 % faster than ``no_grad`` on a CPU); the result is
        cloned out of it, so Motion Optimization's torch path can take gradients of what
        follows from it."""
        b = x_t.shape[0]
        cfg_on = guidance_scale != 1.0
        reps = 2 if cfg_on else 1
        with torch.inference_mode():
            xx = x_t.repeat(reps, 1, 1)
            tt = torch.full((b * reps,), t, device=x_t.device, dtype=torch.long)
            text_rep = text.repeat(reps, 1)
            fm = frame_mask.repeat(reps, 1)
            keep = torch.cat([torch.ones(b, dtype=torch.bool), torch.zeros(b * (reps - 1), dtype=torch.bool)]).to(x_t.device)
            residuals = None
            if control_inputs is not None and self.controlnet is not None:
                inputs = {k: v.repeat(reps, 1, 1) for k, v in control_inputs.items()}
                residuals = self.controlnet(xx, tt, text_rep, fm, inputs, text_keep=keep)
            out = self.denoiser(xx, tt, text_rep, fm, text_keep=keep, residuals=residuals)
            if cfg_on:
                cond, uncond = out[:b], out[b:]
                out = uncond + guidance_scale * (cond - uncond)
        return out.clone()

    def generate(
        self,
        prompts: list[str],
        lengths: list[int],
        controls: Controls | None = None,
        options: GenerationOptions | None = None,
    ) -> Generation:
        """Sample one finished motion per prompt; ``lengths`` in frames, ``controls`` in world
        space. Sample ``i`` is reproducible on its own: its noise comes from its own seed."""
        opts = options or GenerationOptions()
        b = len(prompts)
        if len(lengths) != b:
            raise ShapeError(f"lengths: expected {b} values (one per prompt), got {len(lengths)}")
        if any(not 2 <= n <= self.ckpt.model_cfg.max_frames for n in lengths):
            raise ShapeError(f"lengths: each must be in 2..{self.ckpt.model_cfg.max_frames} frames, got {lengths}")
        frames = max(lengths)
        if controls is None:
            controls = Controls.empty(b, frames, self.skeleton.n_joints)
        if controls.batch != b or controls.frames != frames:
            raise ShapeError(f"controls: expected batch {b} and {frames} frames, got {controls.batch} and {controls.frames}")
        seeds = opts.sample_seeds(b)
        x = self.sample(prompts, lengths, controls, opts, seeds)
        raw = (x * self.std + self.mean).cpu().numpy().astype(np.float32)
        raw_joints = kinematics.recover_joints(raw, skeleton=self.skeleton)
        features, joints = raw.copy(), raw_joints.copy()
        names = ("traj", "traj_mask", "poses", "pose_mask", "joint_mask", *controls.finish_arrays())
        arrays = {k: getattr(controls, k).cpu().numpy() for k in names}
        finish = FinishOptions(foot_cleanup=opts.foot_cleanup, smoothing=opts.smoothing)
        for i, n in enumerate(lengths):
            row = {k: a[i, :n] for k, a in arrays.items()}
            features[i, :n], joints[i, :n] = finish_motion(raw[i, :n], self.skeleton, **row, options=finish)
        return Generation(features, joints, list(lengths), seeds, raw, raw_joints, x.cpu())

    def noise_source(self, seeds: Sequence[int], frames: int) -> Callable[[], torch.Tensor]:
        """Draws ``[B, frames, D]`` noise per call, row ``i`` from its own generator seeded
        ``seeds[i]``: the initial sample, then each reverse step's noise. A row is drawn at the
        model's full length and cut, so it depends neither on the batch nor on its longest motion."""
        cfg = self.ckpt.model_cfg
        generators = [torch.Generator().manual_seed(int(s)) for s in seeds]
        return lambda: torch.stack([torch.randn(cfg.max_frames, cfg.feature_dim, generator=g)[:frames] for g in generators])

    def sample(
        self, prompts: list[str], lengths: list[int], controls: Controls, opts: GenerationOptions, seeds: list[int]
    ) -> torch.Tensor:
        """The sampler alone: normalised features ``[B, T, D]`` after the reverse process,
        Motion Optimization and foot planting, zero past each length."""
        frames = controls.frames
        controls = controls.to(self.device)
        frame_mask = torch.arange(frames)[None] < torch.tensor(lengths)[:, None]
        frame_mask = frame_mask.to(self.device)
        # One prompt, one motion at a time: a sample's numbers then do not depend on what else
        # is in the batch (batched matrix products round differently, and a hundred steps turn
        # that into millimetres), and on two CPU cores it is no slower.
        codes: dict[str, torch.Tensor] = {}
        for p in prompts:
            if p not in codes:
                codes[p] = self.text_encoder.encode([p]).to(self.device)
        text = [codes[p] for p in prompts]

        use_controls = opts.use_controlnet and self.controlnet is not None
        control_inputs = None
        if use_controls:
            control_inputs = {k: v.to(self.device) for k, v in encoder_inputs(controls, self.skeleton, self.ckpt.control_cfg, (self.mean, self.std)).items()}
        has_targets = bool(controls.traj_mask.any() or controls.pose_mask.any() or controls.has_paths)
        guidance = self.guidance_config(opts)
        guide = None
        if guidance is not None and has_targets:
            guide = MotionOptimization(guidance, controls, self.mean, self.std, self.skeleton)

        scheduler = DiffusionScheduler(self.schedule, eta=opts.eta)
        timesteps = scheduler.set_timesteps(opts.steps)
        schedule = timesteps.tolist()
        noise = self.noise_source(seeds, frames)
        x = noise().to(self.device)
        for i, t in enumerate(tqdm(schedule, desc="sampling", disable=not opts.progress, leave=False)):
            x0 = torch.zeros_like(x)
            scale = opts.guidance_scale if t >= opts.cfg_min_t else 1.0
            for k, n in enumerate(lengths):
                inputs = None if control_inputs is None else {name: v[k : k + 1, :n] for name, v in control_inputs.items()}
                x0[k : k + 1, :n] = self.predict_x0(x[k : k + 1, :n], t, text[k], frame_mask[k : k + 1, :n], inputs, scale)
            t_next = schedule[i + 1] if i + 1 < len(schedule) else -1

            def hook(mean: torch.Tensor, var: torch.Tensor, t: int = t, t_next: int = t_next) -> torch.Tensor:
                if guide is None:
                    return mean
                stride = guide.cfg.variance_stride
                return guide(mean, torch.full_like(var, scheduler.guidance_variance(t, t_next, stride)), t, t_next)

            out = scheduler.step(x0, t, x, noise=noise, mean_hook=hook)
            x = out.prev_sample
            if opts.callback is not None:
                opts.callback(i + 1, len(schedule))
        x = x * frame_mask[..., None]
        if opts.foot_plant is not None:
            fixed = controls.pose_mask | controls.leg_path_frames(LEG_JOINTS)
            planted = plant_feet(x * self.std + self.mean, self.skeleton, opts.foot_plant, frame_mask, fixed=fixed)
            x = (planted - self.mean) / self.std * frame_mask[..., None]
        return x

    def edit(
        self,
        motion: MotionFile,
        *,
        span: tuple[int, int] | None = None,
        fill: int | None = None,
        text: str | None = None,
        keyframes: list[dict] | None = None,
        keep_path: bool = True,
        options: GenerationOptions | None = None,
    ) -> MotionFile:
        """``motion`` with frames ``span[0]..span[1]-1`` regenerated and the rest held exactly,
        or (``fill=N``) every Nth frame kept and the frames between regenerated (:mod:`ikmo.edit`)."""
        from ikmo.edit import edit_motion

        return edit_motion(self, motion, span=span, fill=fill, text=text, keyframes=keyframes, keep_path=keep_path, options=options)

    def generate_spec(self, spec: MotionSpec, *, samples: int = 1, options: GenerationOptions | None = None) -> list[MotionFile]:
        """``samples`` finished motions for ``spec`` (sample ``i`` seeded ``options.seed + i``)
        as motion files, with their controls and provenance: what ``ikmo generate`` writes."""
        from ikmo.motion_file import MotionFile

        opts = options or GenerationOptions()
        if spec.length > self.ckpt.model_cfg.max_frames or spec.texts:
            from ikmo.long import long_motion_file

            return [long_motion_file(self, spec, seed=s, options=opts) for s in opts.sample_seeds(samples)]
        controls = spec.to_controls()
        start = time.time()
        gen = self.generate([spec.prompt] * samples, [spec.length] * samples, controls.repeat(samples), opts)
        seconds = time.time() - start
        c = {k: v[0].numpy() for k, v in (("traj", controls.traj), ("traj_mask", controls.traj_mask),
                                            ("poses", controls.poses), ("pose_mask", controls.pose_mask))}  # fmt: skip
        guidance = self.guidance_config(opts)
        motions = []
        for i in range(samples):
            joints = gen.joints[i]
            meta = {
                "generator": "ikmo",
                "model": str(self.ckpt.meta.get("source", "")) or self.ckpt.kind,
                "variant": self.ckpt.meta.get("variant"),
                "seed": gen.seeds[i],
                "steps": opts.steps,
                "guidance_scale": opts.guidance_scale,
                "cfg_min_t": opts.cfg_min_t,
                "controlnet": opts.use_controlnet,
                "optimization": guidance.to_dict() if guidance is not None else None,
                "foot_plant": opts.foot_plant.to_dict() if opts.foot_plant is not None else None,
                "foot_cleanup": opts.foot_cleanup and self.skeleton.name == "humanml3d",
                "smoothing": opts.smoothing if self.skeleton.name == "humanml3d" else 0.0,
                "rigid": True,
                # How far finishing moved the pelvis: onto its path, and the jitter removal's
                # millimetres (0 where the sampler met the path and smoothing is off).
                "pelvis_correction_m": float(np.linalg.norm(joints[:, 0] - gen.raw_joints[i, :, 0], axis=-1).max()),
                "seconds_per_motion": seconds / samples,
                "spec": spec.model_dump(mode="json"),
            }
            motions.append(
                MotionFile(
                    joints=joints,
                    skeleton=self.skeleton.name,
                    fps=self.skeleton.fps,
                    text=spec.prompt,
                    features=gen.features[i],
                    traj=c["traj"],
                    traj_mask=c["traj_mask"],
                    poses=kinematics.align_pose(joints, c["poses"], c["pose_mask"], c["traj"], c["traj_mask"]),
                    pose_mask=c["pose_mask"],
                    joint_mask=controls.pose_targets[0].numpy(),
                    meta=meta,
                )
            )
        return motions
