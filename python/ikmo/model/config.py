"""Model and control configuration, as plain dataclasses saved beside the weights."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any


@dataclass(frozen=True)
class ModelConfig:
    """The denoiser's shape. Defaults are the CPU preset; ``PRESETS["paper"]`` is the paper's."""

    feature_dim: int = 263  # 263 HumanML3D, 251 KIT
    skeleton: str = "humanml3d"
    latent_dim: int = 256
    layers: int = 4
    heads: int = 4
    ff_dim: int = 512
    dropout: float = 0.1
    attention_dropout: float = 0.1  # dropout on attention weights (MDM: same as dropout)
    max_frames: int = 196
    text_encoder: str = "minilm"
    text_dim: int = 384
    text_drop_prob: float = 0.1  # classifier-free guidance: text dropped this often in training
    diffusion_steps: int = 1000
    noise_schedule: str = "cosine"

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ModelConfig:
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"model config: unknown keys {sorted(unknown)}")
        return cls(**d)

    def __post_init__(self) -> None:
        if self.latent_dim % self.heads:
            raise ValueError(f"latent_dim ({self.latent_dim}) must be a multiple of heads ({self.heads})")
        if not 0 <= self.text_drop_prob < 1:
            raise ValueError(f"text_drop_prob must be in [0, 1), got {self.text_drop_prob}")


PRESETS: dict[str, ModelConfig] = {
    # The paper's (MDM/OmniControl) sizes.
    "paper": ModelConfig(latent_dim=512, layers=8, heads=4, ff_dim=1024, dropout=0.1),
    # Trains on a 2-core CPU in hours; the shipped default uses it. No dropout on the attention
    # weights: on CPU it forces the slow attention path (a random mask per head and pair).
    "cpu": ModelConfig(latent_dim=256, layers=4, heads=4, ff_dim=512, dropout=0.1, attention_dropout=0.0),
    # For tests: seconds.
    "tiny": ModelConfig(latent_dim=32, layers=2, heads=2, ff_dim=64, dropout=0.0, attention_dropout=0.0),
}


@dataclass(frozen=True)
class ControlConfig:
    """The Motion ControlNet and its encoders.

    ``mode="dual"`` is IKMo: separate Trajectory and Pose encoders, fused. ``"single"`` is the
    OmniControl-style baseline: one hint encoder over global positions of the pelvis and the
    keyframe joints.
    """

    mode: str = "dual"
    fusion: str = "sum"  # "sum" or "concat" (concatenate, then a linear layer)
    encoder_hidden: int = 256
    pose_rotation_deg: float = 15.0  # max random global pose rotation in training; 0 turns it off
    sparsity_levels: tuple[str, ...] = ("1", "2", "5", "25%", "100%")  # frame counts or shares of the length
    traj_scale: float = 2.0  # metres to encoder units: positions are divided by this
    # The control encoders' last layer: "zero" (then encoder and zero_out both start at zero,
    # and the encoder's gradient is exactly zero until zero_out has grown) or "default"
    # (PyTorch's init: controls enter the copy at once; zero_out alone keeps a fresh
    # ControlNet from changing the base model). See docs/training.md, "Why the ControlNet opens slowly".
    encoder_init: str = "zero"
    # Train the copy of the denoiser's encoder (the paper's ControlNet). Until 2026-12-17 the copy
    # was frozen by mistake (it was copied from the frozen base, requires_grad and all): the
    # shipped model's ControlNet trained only its control encoders and zero_out layers.
    train_copy: bool = True
    # The Trajectory Encoder also reads, per frame, the velocity of the path through the given
    # points (linear between them, still outside them) and how far the nearest given point is:
    # what the root-velocity features need, as a local signal, instead of differences of
    # absolute positions the network would have to learn to take across frames.
    traj_velocity: bool = False
    # A third encoder reads the controls written as the features they decide (ikmo/control_hints.py:
    # root velocities walking the path, the keyframes' ric), normalised like the model's output.
    feature_hint: bool = False
    hint_path: str = "linear"  # the root hint between given points: "linear" or "spline" (continuous velocity)
    # The ControlNet also adds a per-frame correction to the denoiser's output (a zero-initialised
    # head over the feature hints and the copy's last hidden state): the short path from a hint
    # to the feature it names, which the residuals through the frozen output layer take
    # thousands of steps to learn. Needs ``feature_hint``.
    output_skip: bool = False
    # The ControlNet also blends the denoiser's output towards the feature hints, one learned
    # weight in [0, 1] per frame for the root's four features together and one for the
    # keyframe's joints (a zero-initialised gate: a fresh ControlNet changes nothing). Moving the
    # root's rotation and velocities together keeps the path they integrate to: copying either
    # alone halfway from an exact hint doubled the probe's pelvis error (docs/training.md).
    output_gate: bool = False
    # Where the gate may move the root: "path", every frame of a motion with a trajectory; or
    # "between", only from the start to the last given point. After it the root hint stands
    # still, which a caption such as "runs forward" contradicts; with one or two given points
    # that is half the motion or more (docs/training.md, "The root gate only up to the last given point").
    root_gate: str = "path"
    # What the gate reads: "hidden", the hint's masks and flags, the noise level and the copy's
    # last hidden state; or "hint", all but the hidden state, so that it opens as far on motions
    # unlike its training data (docs/training.md, "Why the learned control lost unseen paths").
    gate_reads: str = "hidden"
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.mode not in ("dual", "single"):
            raise ValueError(f"control mode: expected 'dual' or 'single', got {self.mode!r}")
        if self.fusion not in ("sum", "concat"):
            raise ValueError(f"control fusion: expected 'sum' or 'concat', got {self.fusion!r}")
        if (self.output_skip or self.output_gate) and not self.feature_hint:
            raise ValueError("control output_skip and output_gate need feature_hint: they read the feature hints")
        if self.hint_path not in ("linear", "spline"):
            raise ValueError(f"control hint_path: expected 'linear' or 'spline', got {self.hint_path!r}")
        if self.root_gate not in ("path", "between"):
            raise ValueError(f"control root_gate: expected 'path' or 'between', got {self.root_gate!r}")
        if self.gate_reads not in ("hidden", "hint"):
            raise ValueError(f"control gate_reads: expected 'hidden' or 'hint', got {self.gate_reads!r}")
        if self.feature_hint and self.mode != "dual":
            raise ValueError("control feature_hint: only the dual mode has it")
        if self.encoder_init not in ("zero", "default"):
            raise ValueError(f"control encoder_init: expected 'zero' or 'default', got {self.encoder_init!r}")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["sparsity_levels"] = list(self.sparsity_levels)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ControlConfig:
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"control config: unknown keys {sorted(unknown)}")
        d = dict(d)
        if "sparsity_levels" in d:
            d["sparsity_levels"] = tuple(d["sparsity_levels"])
        return cls(**d)
