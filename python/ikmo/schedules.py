"""Named sampling schedules: how many denoiser calls and how much Motion Optimization a
motion gets. ``ikmo generate``, ``ikmo serve``, the Blender add-on and the evaluation's default
protocol all take :data:`DEFAULT_SCHEDULE`; ``full`` is the previous default, kept as the
reference the fast one is judged against (``benchmarks/speed.py``, ``ikmo eval --schedule``).

Both run the same Motion Optimization iterations in the same places (``GuidanceConfig.iterations``
gives every sampler the iterations of the original steps it spans), so fewer sampler steps do
not weaken the guidance. ``fast`` leaves out the refinement's retries: on the evaluation's
held-out controls they never ran (the quick protocol's numbers were identical with and without
them), while on a hard request they cost up to six more rounds of 5 000 iterations for a
pelvis the finishing stage pins to its trajectory anyway (``ikmo.finish.pin_pelvis``).

Why 8 steps (the default protocol, 80 motions × 3 levels × 3 seeds, against ``full``; numbers
in docs/benchmarks.md): no metric's point difference is worse than its margin at 8 or at 10
steps, and none is found worse; 8 steps are 1.2× faster than 10.

Why text guidance on the first five steps only (``cfg_min_t`` = 300: the steps at t = 285, 143
and 0 run the conditional pass alone, half the network's work): against the same 8 steps with
guidance on every step, on the same protocol, motions, seeds and noise, every metric is
non-inferior (R-precision top-1 0.909 vs 0.908, FID 5.46 vs 5.53; the pelvis-relative
in-between error 0.6 mm lower, a finding), and a call takes 12 % less. ``early_cap`` (fewer
early Motion Optimization iterations per step) was tried with it and left out: at 400 a
finished trajectory point was missed by more than 20 cm where none was before.
``--steps N`` keeps the schedule's other settings (``ikmo generate --steps 100`` guides the
text on its steps with t ≥ 300 only); ``--schedule full`` is the previous default whole.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # torch is imported with the sampler, not with the command line's options
    from ikmo.diffusion.guidance import GuidanceConfig


@dataclass(frozen=True)
class Schedule:
    """One named schedule: sampler steps and the Motion Optimization settings it overrides."""

    name: str
    steps: int
    guidance: dict[str, Any] = field(default_factory=dict)  # GuidanceConfig overrides
    cfg_min_t: int = 0  # classifier-free guidance on the steps with t >= this only (0: every step)
    summary: str = ""

    def guidance_config(self, **overrides: Any) -> GuidanceConfig:
        """This schedule's Motion Optimization settings, with ``overrides`` (e.g. ``tau``) on top."""
        from ikmo.diffusion.guidance import GuidanceConfig

        return replace(GuidanceConfig(**self.guidance), **overrides)


SCHEDULES: dict[str, Schedule] = {
    "fast": Schedule("fast", 8, {"retry_rounds": 0}, cfg_min_t=300,
                     summary="8 sampler steps, text guidance on the first 5, no refinement retries (the default)"),
    "full": Schedule("full", 100, {}, summary="100 sampler steps, refinement retries (the previous default)"),
}
DEFAULT_SCHEDULE = "fast"


def schedule_help() -> str:
    """The schedules for a command's ``--schedule`` help."""
    return "; ".join(f"{s.name}: {s.summary}" for s in SCHEDULES.values())


def get_schedule(name: str | None) -> Schedule:
    """The schedule called ``name`` (None: the default); a clear error for an unknown name."""
    key = DEFAULT_SCHEDULE if name is None else name
    if key not in SCHEDULES:
        raise ValueError(f"schedule: expected one of {', '.join(SCHEDULES)}, got {name!r}")
    return SCHEDULES[key]


__all__ = ["DEFAULT_SCHEDULE", "SCHEDULES", "Schedule", "get_schedule", "schedule_help"]
