"""Noise schedules, samplers (DDPM and respaced/DDIM), and Motion Optimization guidance."""

from ikmo.diffusion.guidance import GuidanceConfig, MotionOptimization
from ikmo.diffusion.schedule import NoiseSchedule
from ikmo.diffusion.scheduler import DiffusionScheduler, SchedulerOutput

__all__ = ["DiffusionScheduler", "GuidanceConfig", "MotionOptimization", "NoiseSchedule", "SchedulerOutput"]
