"""Variance schedules of the forward process (MDM uses the cosine one with T = 1000)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch


def cosine_betas(steps: int, max_beta: float = 0.999) -> torch.Tensor:
    """Nichol & Dhariwal's cosine schedule: ᾱ(t) = cos²((t/T + s)/(1 + s) · π/2), s = 0.008."""

    def alpha_bar(t: float) -> float:
        return math.cos((t + 0.008) / 1.008 * math.pi / 2) ** 2

    return torch.tensor(
        [min(1 - alpha_bar((i + 1) / steps) / alpha_bar(i / steps), max_beta) for i in range(steps)], dtype=torch.float64
    )


def linear_betas(steps: int) -> torch.Tensor:
    """Ho et al.'s linear schedule, scaled to the step count."""
    scale = 1000 / steps
    return torch.linspace(scale * 1e-4, scale * 0.02, steps, dtype=torch.float64)


@dataclass(frozen=True)
class NoiseSchedule:
    """ᾱ and the derived coefficients of a schedule, in float64."""

    betas: torch.Tensor

    @classmethod
    def named(cls, name: str, steps: int) -> NoiseSchedule:
        if steps < 1:
            raise ValueError(f"diffusion steps must be positive, got {steps}")
        if name == "cosine":
            return cls(cosine_betas(steps))
        if name == "linear":
            return cls(linear_betas(steps))
        raise ValueError(f"noise schedule: expected 'cosine' or 'linear', got {name!r}")

    @property
    def steps(self) -> int:
        return int(self.betas.shape[0])

    @property
    def alphas_cumprod(self) -> torch.Tensor:
        return torch.cumprod(1 - self.betas, dim=0)

    def add_noise(self, x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """Sample ``q(x_t | x_0)``: ``sqrt(ᾱ_t) x0 + sqrt(1 - ᾱ_t) ε``."""
        ab = self.alphas_cumprod.to(x0.device)[t].to(x0.dtype)
        shape = (-1,) + (1,) * (x0.ndim - 1)
        return ab.sqrt().view(shape) * x0 + (1 - ab).sqrt().view(shape) * noise
