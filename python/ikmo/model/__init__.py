"""The IKMo networks: the MDM-style denoiser, the Motion ControlNet and its encoders."""

from ikmo.model.config import PRESETS, ControlConfig, ModelConfig
from ikmo.model.controlnet import MotionControlNet
from ikmo.model.denoiser import MotionDenoiser

__all__ = ["PRESETS", "ControlConfig", "ModelConfig", "MotionControlNet", "MotionDenoiser"]
