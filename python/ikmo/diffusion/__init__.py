"""Noise schedules, samplers (DDPM and respaced/DDIM), Motion Optimization guidance and foot planting."""

from ikmo.diffusion.foot_plant import FootPlantConfig, plant_feet
from ikmo.diffusion.guidance import GuidanceConfig, MotionOptimization
from ikmo.diffusion.schedule import NoiseSchedule
from ikmo.diffusion.scheduler import DiffusionScheduler, SchedulerOutput

__all__ = ["DiffusionScheduler", "FootPlantConfig", "GuidanceConfig", "MotionOptimization", "NoiseSchedule", "SchedulerOutput", "plant_feet"]
