"""The reverse process as a config-bearing scheduler, diffusers-style: it holds no weights and
never calls a model; ``step`` maps (predicted x0, t, x_t) to the previous sample.

``set_timesteps(K)`` respaces the chain to K steps (guided-diffusion's respacing: a subset of
timesteps with betas recomputed so ᾱ is preserved). ``eta=1`` samples DDPM posteriors on the
respaced chain; ``eta=0`` is deterministic DDIM. With K = T and eta = 1 it is plain DDPM.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ikmo.diffusion.schedule import NoiseSchedule


@dataclass
class SchedulerOutput:
    """One reverse step: the sample for the next step, and the posterior's parts."""

    prev_sample: torch.Tensor
    mean: torch.Tensor
    variance: torch.Tensor  # per batch element, broadcastable (0 at the last step)
    pred_original_sample: torch.Tensor


class DiffusionScheduler:
    """Reverse-process steps over a (possibly respaced) subset of the training timesteps."""

    def __init__(self, schedule: NoiseSchedule, eta: float = 1.0) -> None:
        if not 0.0 <= eta <= 1.0:
            raise ValueError(f"eta must be in [0, 1], got {eta}")
        self.schedule = schedule
        self.eta = eta
        self.timesteps: torch.Tensor | None = None
        self._ab: torch.Tensor | None = None

    @property
    def train_steps(self) -> int:
        return self.schedule.steps

    def set_timesteps(self, steps: int | None = None) -> torch.Tensor:
        """Use ``steps`` evenly spaced timesteps (default: all of them); returns them, descending."""
        total = self.train_steps
        steps = total if steps is None else steps
        if not 1 <= steps <= total:
            raise ValueError(f"steps must be in 1..{total}, got {steps}")
        # Evenly spaced, always including t = T-1 and t = 0 (guided-diffusion's "space_timesteps").
        if steps == 1:
            kept = torch.tensor([total - 1])
        else:
            kept = torch.round(torch.linspace(0, total - 1, steps)).long().unique()
        self.timesteps = kept.flip(0)
        self._ab = self.schedule.alphas_cumprod[kept].flip(0)  # ᾱ at each kept step, descending t
        return self.timesteps

    def _require(self) -> tuple[torch.Tensor, torch.Tensor]:
        if self.timesteps is None or self._ab is None:
            raise ValueError("call set_timesteps() before step()")
        return self.timesteps, self._ab

    def index_of(self, t: int) -> int:
        timesteps, _ = self._require()
        hits = (timesteps == t).nonzero()
        if hits.numel() == 0:
            raise ValueError(f"timestep {t} is not on the current schedule")
        return int(hits[0, 0])

    def posterior(self, pred_x0: torch.Tensor, t: int, x_t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and variance of ``q(x_prev | x_t, x0)`` on the respaced chain (DDIM with ``eta``)."""
        _, ab = self._require()
        i = self.index_of(t)
        ab_t = float(ab[i])
        ab_prev = float(ab[i + 1]) if i + 1 < len(ab) else 1.0
        var = self._posterior_variance(ab_t, ab_prev)
        eps = (x_t - ab_t**0.5 * pred_x0) / (1 - ab_t) ** 0.5
        mean = ab_prev**0.5 * pred_x0 + max(1 - ab_prev - var, 0.0) ** 0.5 * eps
        return mean, torch.full((x_t.shape[0],), var, dtype=x_t.dtype, device=x_t.device)

    def guidance_variance(self, t: int, t_next: int, min_stride: int) -> float:
        """The posterior variance (times eta²) that scales Motion Optimization's step at ``t``:
        that of a reverse step from ``t`` spanning at least ``min_stride`` original steps
        (to ``min(t_next, t - min_stride)``, ``-1`` meaning past t = 0). A respaced step's
        variance grows with its stride, so without the floor the full chain's high-noise steps
        guide ~10x more weakly than 100 respaced steps', and more trajectories were missed."""
        ab = self.schedule.alphas_cumprod
        prev = min(t_next, t - max(min_stride, 1))
        return self._posterior_variance(float(ab[t]), float(ab[prev]) if prev >= 0 else 1.0)

    def _posterior_variance(self, ab_t: float, ab_prev: float) -> float:
        """Variance of the DDPM posterior of a step from ᾱ_t to ᾱ_prev, scaled by eta² (DDIM's
        σ²); 0 for the step onto the data (ᾱ_prev = 1)."""
        if ab_prev >= 1.0:
            return 0.0
        return self.eta**2 * (1 - ab_t / ab_prev) * (1 - ab_prev) / (1 - ab_t)

    def step(
        self,
        pred_x0: torch.Tensor,
        t: int,
        x_t: torch.Tensor,
        *,
        generator: torch.Generator | None = None,
        noise=None,
        mean_hook=None,
    ) -> SchedulerOutput:
        """One reverse step. ``mean_hook(mean, variance) -> mean`` may adjust the posterior
        mean before noise is added (that is where Motion Optimization acts). ``noise()``, when
        given, draws the step's noise (shaped like ``x_t``) instead of ``generator``, so a
        caller can give every sample its own generator; it is called only when noise is added."""
        mean, var = self.posterior(pred_x0, t, x_t)
        if mean_hook is not None:
            mean = mean_hook(mean, var)
        if float(var[0]) > 0:
            if noise is not None:
                noise = noise().to(device=x_t.device, dtype=x_t.dtype)
            else:
                noise = torch.randn(x_t.shape, generator=generator, device=x_t.device, dtype=x_t.dtype)
            prev = mean + var.sqrt().view(-1, *([1] * (x_t.ndim - 1))) * noise
        else:
            prev = mean
        return SchedulerOutput(prev_sample=prev, mean=mean, variance=var, pred_original_sample=pred_x0)

    def init_noise(self, shape: tuple[int, ...], generator: torch.Generator | None = None) -> torch.Tensor:
        """The starting sample x_T ~ N(0, I)."""
        return torch.randn(shape, generator=generator)
