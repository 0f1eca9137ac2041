"""Training configuration: one dataclass, read from YAML/TOML and overridden by flags."""

from __future__ import annotations

import json
import math
import os
import re
import tomllib
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import yaml

from ikmo.errors import IkmoError

#: Where the keyframe-kink term (train/control_loss.py) measures the error: root-relative or in the world.
KINK_FRAMES = ("pelvis", "world")


class ConfigError(IkmoError, ValueError):
    """A training config file or flag is wrong."""


#: The speed factors ``speed_augment`` may use: half to twice the clip's speed, past which a
#: walk is no longer the walk its caption names.
MIN_SPEED, MAX_SPEED = 0.5, 2.0


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run needs. ``task`` is ``"base"`` or ``"control"``."""

    task: str = "base"
    data: str = ""  # HumanML3D-style folder
    out: str = "runs/base"
    preset: str = "cpu"  # ModelConfig preset (base task)
    model: dict[str, Any] = field(default_factory=dict)  # overrides of the preset
    control: dict[str, Any] = field(default_factory=dict)  # ControlConfig fields (control task)
    base: str = ""  # base checkpoint (control task)
    steps: int = 20000
    stop_at: int = 0  # stop (resumably) once this step is reached; 0 = run all `steps`
    budget: float = 0.0  # wall-clock seconds; stop (resumably) after the step that crosses it; 0 = none
    batch_size: int = 64
    lr: float = 1e-4  # the paper trains 1e-5 for far longer on a GPU
    weight_decay: float = 0.0
    warmup: int = 500
    lr_schedule: str = "cosine"  # "constant" or "cosine" (decays to lr_final_ratio × lr at the last step)
    lr_final_ratio: float = 0.1
    grad_clip: float = 1.0
    seed: int = 0
    num_workers: int = 2
    save_every: int = 1000
    log_every: int = 50
    # bfloat16 autocast: True, False, or "auto" (on where the hardware computes it natively: CUDA
    # GPUs with bf16, CPUs with AVX512-BF16 or AMX; elsewhere torch emulates it, 14x slower here).
    bf16: bool | str = False
    device: str = "auto"
    threads: int = 0  # torch threads; 0 = torch's default
    diagnostics: bool = False  # control task: log gradient norms per part and the pelvis error with/without it
    # Control task: weights of the position loss on the predicted x0 (m², train/control_loss.py):
    # the pelvis at trajectory frames and the root-relative joints at keyframe frames. 0 = the
    # paper's feature MSE alone.
    traj_loss: float = 0.0
    pose_loss: float = 0.0
    # Control task: weight of the keyframe-kink term (m², train/control_loss.py): the predicted
    # x0's error may not jump at a keyframe against the frames beside it. 0: off. The error is
    # root-relative ("pelvis") or in the world ("world", the pelvis's own kinks in it).
    keyframe_kink_loss: float = 0.0
    keyframe_kink_frame: str = "pelvis"
    # Control task: the feature MSE's weight on the root's velocities and height (dims 0-3, the
    # pelvis path) relative to the other features, the whole normalised to mean 1.
    root_loss_weight: float = 1.0
    # Control task: the learning rate of the ControlNet's output heads (the output skip and gate,
    # ControlConfig) is this many times ``lr``. Adam moves a weight by about lr per step, so at
    # lr 2e-4 a zero-started head needs thousands of steps to reach the size a control needs.
    # (The zero_out layers keep ``lr``: at 10x their control-blind residuals tripled the probe's
    # pelvis error within 250 steps, docs/training.md.)
    head_lr_mult: float = 1.0
    # How often a training caption is one written from the clip's motion (texts_generated/, made
    # by `ikmo data captions`) instead of one of its own; the evaluation keeps its own captions.
    generated_captions: float = 0.0
    # Diffusion steps drawn in training, uniform in [lo, hi) (empty: all of them): the control
    # task can train where control matters (high noise), the model issue's experiment.
    timesteps: tuple[int, ...] = ()
    # Speed augmentation (ikmo.data.retime; HumanML3D): ``speed_share`` of the clips played at a
    # factor drawn log-uniformly in [lo, hi] (empty: off), so the trajectory encoder sees paths
    # at speeds no clip had.
    speed_augment: tuple[float, ...] = ()
    speed_share: float = 0.5
    # Control task: the share of noisy inputs made from their clip walked along a bent path
    # (ikmo.train.drift), the target staying the clip, so the gate learns to trust the hint
    # where the sampler's own motion has drifted from it. 0: off.
    drift_augment: float = 0.0

    def __post_init__(self) -> None:
        if self.task not in ("base", "control"):
            raise ConfigError(f"task: expected 'base' or 'control', got {self.task!r}")
        for name in ("steps", "batch_size", "save_every", "log_every"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name}: must be positive, got {getattr(self, name)}")
        object.__setattr__(self, "timesteps", tuple(int(v) for v in self.timesteps))  # a list in YAML
        if self.timesteps and not (len(self.timesteps) == 2 and 0 <= self.timesteps[0] < self.timesteps[1]):
            raise ConfigError(f"timesteps: expected [lo, hi] with 0 <= lo < hi, got {list(self.timesteps)}")
        object.__setattr__(self, "speed_augment", tuple(float(v) for v in self.speed_augment))
        if self.speed_augment and not (len(self.speed_augment) == 2 and MIN_SPEED <= self.speed_augment[0] <= self.speed_augment[1] <= MAX_SPEED):
            raise ConfigError(f"speed_augment: expected [lo, hi] with {MIN_SPEED} <= lo <= hi <= {MAX_SPEED}, got {list(self.speed_augment)}")
        if not 0.0 <= self.speed_share <= 1.0:
            raise ConfigError(f"speed_share: expected a share in [0, 1], got {self.speed_share}")
        if not 0.0 <= self.drift_augment <= 1.0:
            raise ConfigError(f"drift_augment: expected a share in [0, 1], got {self.drift_augment}")
        if self.drift_augment > 0 and self.task != "control":
            raise ConfigError("drift_augment: only the control task has a hint to trust")
        if not 0.0 <= self.generated_captions <= 1.0:
            raise ConfigError(f"generated_captions: expected a share in [0, 1], got {self.generated_captions}")
        if not (self.head_lr_mult > 0 and math.isfinite(self.head_lr_mult)):
            raise ConfigError(f"head_lr_mult: expected a factor > 0, got {self.head_lr_mult}")
        for name in ("traj_loss", "pose_loss", "keyframe_kink_loss", "root_loss_weight"):
            if not (getattr(self, name) >= 0 and math.isfinite(getattr(self, name))):
                raise ConfigError(f"{name}: expected a weight >= 0, got {getattr(self, name)}")
        if self.keyframe_kink_frame not in KINK_FRAMES:
            raise ConfigError(f"keyframe_kink_frame: expected one of {', '.join(KINK_FRAMES)}, got {self.keyframe_kink_frame!r}")
        if self.bf16 not in (True, False, "auto"):
            raise ConfigError(f"bf16: expected true, false or 'auto', got {self.bf16!r}")
        if self.lr <= 0:
            raise ConfigError(f"lr: must be positive, got {self.lr}")
        if not (self.budget >= 0 and math.isfinite(self.budget)):
            raise ConfigError(f"budget: expected seconds >= 0 (0: none), got {self.budget}")
        if self.lr_schedule not in ("constant", "cosine"):
            raise ConfigError(f"lr_schedule: expected 'constant' or 'cosine', got {self.lr_schedule!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def with_overrides(self, **overrides: Any) -> TrainConfig:
        known = {f.name for f in fields(self)}
        unknown = set(overrides) - known
        if unknown:
            raise ConfigError(f"unknown training option(s): {sorted(unknown)}")
        return replace(self, **{k: v for k, v in overrides.items() if v is not None})


def _read_mapping(p: Path) -> dict[str, Any]:
    """One config file's own mapping (``extends`` not yet followed)."""
    if not p.is_file():
        raise ConfigError(f"{p}: no such config file")
    text = p.read_text()
    try:
        if p.suffix in (".yaml", ".yml"):
            data = yaml.safe_load(text) or {}
        elif p.suffix == ".toml":
            data = tomllib.loads(text)
        elif p.suffix == ".json":
            data = json.loads(text)
        else:
            raise ConfigError(f"{p}: expected a .yaml, .toml or .json file")
    except (yaml.YAMLError, tomllib.TOMLDecodeError, json.JSONDecodeError) as e:
        raise ConfigError(f"{p}: cannot parse: {e}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: expected a mapping at the top level")
    return data


def _merged(parent: dict[str, Any], child: dict[str, Any]) -> dict[str, Any]:
    """``child`` over ``parent``; a mapping in both (``control``) is merged key by key."""
    out = dict(parent)
    for key, value in child.items():
        out[key] = _merged(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def read_config_file(path: str | Path, _chain: tuple[Path, ...] = ()) -> dict[str, Any]:
    """A config file's options with its ``extends:`` chain followed: ``extends: other.yaml``
    (relative to the file) takes every option of that file, and this file's own options
    override them, so an experiment that changes one thing says only that thing."""
    p = Path(path)
    data = _read_mapping(p)
    parent = data.pop("extends", None)
    if parent is None:
        return data
    if not isinstance(parent, str) or not parent:
        raise ConfigError(f"{p}: extends: expected the path of another config file, got {parent!r}")
    q = (p.parent / os.path.expandvars(os.path.expanduser(parent))).resolve()
    chain = (*_chain, p.resolve())
    if q in chain:
        raise ConfigError(f"{p}: extends {parent} makes a cycle: {' -> '.join(c.name for c in (*chain, q))}")
    return _merged(read_config_file(q, chain), data)


def load_train_config(path: str | Path | None, **overrides: Any) -> TrainConfig:
    """Read a ``.yaml``/``.yml``/``.toml``/``.json`` config (if given; ``extends:`` followed,
    :func:`read_config_file`), then apply flags."""
    data: dict[str, Any] = {}
    if path is not None:
        data = read_config_file(path)
        known = {f.name for f in fields(TrainConfig)}
        unknown = set(data) - known
        if unknown:
            raise ConfigError(f"{path}: unknown option(s) {sorted(unknown)}; known: {sorted(known)}")
    for key in ("data", "out", "base"):  # ~ and $VARS in paths, so one file works on every machine
        if isinstance(data.get(key), str):
            data[key] = os.path.expandvars(os.path.expanduser(data[key]))
    if isinstance(data.get("budget"), str):  # "2h" in a config file
        data["budget"] = parse_duration(data["budget"])
    try:
        return TrainConfig(**data).with_overrides(**overrides)
    except TypeError as e:
        raise ConfigError(str(e)) from None


def parse_duration(text: str) -> float:
    """``"2h"``, ``"90m"``, ``"1h30m"``, ``"45s"`` or plain seconds → seconds."""
    t = str(text).strip().lower()
    if re.fullmatch(r"\d+(\.\d+)?", t):
        return float(t)
    m = re.fullmatch(r"(?:(\d+(?:\.\d+)?)h)?(?:(\d+(?:\.\d+)?)m)?(?:(\d+(?:\.\d+)?)s)?", t)
    if not t or m is None:
        raise ConfigError(f"budget: expected a duration like 2h, 90m, 1h30m or 45s, got {text!r}")
    h, mi, sec = (float(g) if g else 0.0 for g in m.groups())
    return h * 3600 + mi * 60 + sec
