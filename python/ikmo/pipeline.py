"""Generation: text + controls → motion, composing the denoiser, the Motion ControlNet, the
reverse-process scheduler, Motion Optimization and foot planting (diffusers-style: the pipeline
only composes; the scheduler never calls the model, the guidance never reads files)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from ikmo import kin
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
from ikmo.model.checkpoint import Checkpoint
from ikmo.paths import assets_dir
from ikmo.text import TextEncoder, load_text_encoder

DEFAULT_CHECKPOINT = "default"


def default_checkpoint_path() -> Path:
    """The checkpoint shipped inside the package."""
    return assets_dir() / DEFAULT_CHECKPOINT


@dataclass
class GenerationOptions:
    """Sampling settings of one call."""

    steps: int | None = 100  # None: all training steps (plain DDPM)
    guidance_scale: float = 2.5  # classifier-free guidance on the text
    eta: float = 1.0  # 1: DDPM posteriors on the respaced chain; 0: deterministic DDIM
    use_controlnet: bool = True
    optimization: GuidanceConfig | None = field(default_factory=GuidanceConfig)  # None: off
    foot_plant: FootPlantConfig | None = field(default_factory=FootPlantConfig)  # the last stage; None: off
    seed: int = 0
    progress: bool = True


@dataclass
class Generation:
    """Generated motions: de-normalised ``features [B,T,D]``, ``joints [B,T,J,3]``, lengths."""

    features: np.ndarray
    joints: np.ndarray
    lengths: list[int]
    normalized: torch.Tensor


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
    def from_pretrained(cls, path: str | Path | None = None, **kwargs) -> IKMoPipeline:
        """Load ``path`` (a checkpoint folder), or the shipped default model."""
        path = Path(path) if path is not None else default_checkpoint_path()
        return cls(Checkpoint.load(path), **kwargs)

    @torch.no_grad()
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
        halves in one batch; controls stay on in both, only the text is dropped)."""
        b = x_t.shape[0]
        cfg_on = guidance_scale != 1.0
        reps = 2 if cfg_on else 1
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
        if not cfg_on:
            return out
        cond, uncond = out[:b], out[b:]
        return uncond + guidance_scale * (cond - uncond)

    def generate(
        self,
        prompts: list[str],
        lengths: list[int],
        controls: Controls | None = None,
        options: GenerationOptions | None = None,
    ) -> Generation:
        """Sample one motion per prompt; ``lengths`` in frames, ``controls`` in world space."""
        opts = options or GenerationOptions()
        cfg = self.ckpt.model_cfg
        b = len(prompts)
        if len(lengths) != b:
            raise ShapeError(f"lengths: expected {b} values (one per prompt), got {len(lengths)}")
        if any(not 1 <= n <= cfg.max_frames for n in lengths):
            raise ShapeError(f"lengths: each must be in 1..{cfg.max_frames} frames, got {lengths}")
        frames = max(lengths)
        if controls is None:
            controls = Controls.empty(b, frames, self.skeleton.n_joints)
        if controls.batch != b or controls.frames != frames:
            raise ShapeError(f"controls: expected batch {b} and {frames} frames, got {controls.batch} and {controls.frames}")
        controls = controls.to(self.device)
        frame_mask = torch.arange(frames)[None] < torch.tensor(lengths)[:, None]
        frame_mask = frame_mask.to(self.device)
        text = self.text_encoder.encode(list(prompts)).to(self.device)

        use_controls = opts.use_controlnet and self.controlnet is not None
        control_inputs = None
        if use_controls:
            control_inputs = {k: v.to(self.device) for k, v in encoder_inputs(controls, self.skeleton, self.ckpt.control_cfg).items()}
        has_targets = bool(controls.traj_mask.any() or controls.pose_mask.any())
        guide = None
        if opts.optimization is not None and has_targets:
            guide = MotionOptimization(opts.optimization, controls, self.mean, self.std, self.skeleton)

        scheduler = DiffusionScheduler(self.schedule, eta=opts.eta)
        timesteps = scheduler.set_timesteps(opts.steps)
        schedule = timesteps.tolist()
        generator = torch.Generator().manual_seed(opts.seed)
        x = scheduler.init_noise((b, frames, cfg.feature_dim), generator).to(self.device)
        for i, t in enumerate(tqdm(schedule, desc="sampling", disable=not opts.progress, leave=False)):
            x0 = self.predict_x0(x, t, text, frame_mask, control_inputs, opts.guidance_scale)
            t_next = schedule[i + 1] if i + 1 < len(schedule) else -1

            def hook(mean: torch.Tensor, var: torch.Tensor, t: int = t, t_next: int = t_next) -> torch.Tensor:
                if guide is None:
                    return mean
                stride = guide.cfg.variance_stride
                return guide(mean, torch.full_like(var, scheduler.guidance_variance(t, t_next, stride)), t, t_next)

            out = scheduler.step(x0, t, x, generator=generator, mean_hook=hook)
            x = out.prev_sample
        x = x * frame_mask[..., None]
        if opts.foot_plant is not None:
            planted = plant_feet(x * self.std + self.mean, self.skeleton, opts.foot_plant, frame_mask, fixed=controls.pose_mask)
            x = (planted - self.mean) / self.std * frame_mask[..., None]
        features = (x * self.std + self.mean).cpu().numpy().astype(np.float32)
        joints = kin.recover_joints(features, n_joints=self.skeleton.n_joints)
        return Generation(features=features, joints=joints, lengths=list(lengths), normalized=x.cpu())
