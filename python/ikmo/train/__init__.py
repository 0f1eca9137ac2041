"""Training: base (text → motion) and control (Motion ControlNet on a frozen base)."""

from ikmo.train.config import TrainConfig, load_train_config
from ikmo.train.loop import train

__all__ = ["TrainConfig", "load_train_config", "train"]
