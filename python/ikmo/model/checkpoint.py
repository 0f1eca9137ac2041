"""Checkpoints: one folder with ``config.json`` and ``model.safetensors`` (never pickle).

``config.json`` records the architecture (model and control configs), the skeleton and
what the weights were trained on; ``model.safetensors`` holds ``denoiser.*``, optionally
``controlnet.*``, and the feature statistics ``stats.mean``/``stats.std`` the model was
trained with. Saving goes through a temporary folder, so an interrupted save never leaves
a half-written checkpoint.

A checkpoint may carry *variants*: other ControlNets trained on the same frozen base (the
single-mechanism baseline, a model trained without pose rotations), each in
``variants/<name>/`` with its own ``config.json`` and ``model.safetensors`` (``controlnet.*``
only), so ablations share one base and one folder.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

from ikmo.errors import CheckpointError
from ikmo.model.config import ControlConfig, ModelConfig
from ikmo.model.controlnet import MotionControlNet
from ikmo.model.denoiser import MotionDenoiser
from ikmo.skeleton import Skeleton, get_skeleton
from ikmo.utils.atomic import atomic_folder
from ikmo.utils.weights import feature_stats, load_checked, read_weights_folder

FORMAT = "ikmo-checkpoint"
VERSION = 1
CONFIG = "config.json"
WEIGHTS = "model.safetensors"


@dataclass
class Checkpoint:
    """A denoiser, an optional ControlNet, and the statistics they were trained with."""

    model_cfg: ModelConfig
    denoiser: MotionDenoiser
    mean: torch.Tensor
    std: torch.Tensor
    control_cfg: ControlConfig | None = None
    controlnet: MotionControlNet | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def skeleton(self) -> Skeleton:
        return get_skeleton(self.model_cfg.skeleton)

    @property
    def kind(self) -> str:
        return "ikmo" if self.controlnet is not None else "base"

    def save(self, path: str | Path, extra: dict[str, bytes] | None = None, *, half: bool = False) -> Path:
        """Write to the folder ``path`` (replacing an older checkpoint there atomically);
        ``extra`` files (name → bytes, e.g. a training state) are written into it too.
        ``half`` stores the weights as float16 (half the size; loading restores float32)."""
        path = Path(path)
        tensors = _weights("denoiser", self.denoiser, half)
        if self.controlnet is not None:
            tensors.update(_weights("controlnet", self.controlnet, half))
        tensors["stats.mean"] = self.mean.float().contiguous()
        tensors["stats.std"] = self.std.float().contiguous()
        config = {
            "format": FORMAT,
            "version": VERSION,
            "kind": self.kind,
            "model": self.model_cfg.to_dict(),
            "control": self.control_cfg.to_dict() if self.control_cfg is not None else None,
            "meta": self.meta,
        }
        with atomic_folder(path) as tmp:
            save_file(tensors, str(tmp / WEIGHTS), metadata={"format": FORMAT})
            (tmp / CONFIG).write_text(json.dumps(config, indent=2))
            for name, data in (extra or {}).items():
                (tmp / name).write_bytes(data)
        return path

    def add_variant(self, folder: str | Path, name: str, other: Checkpoint, *, half: bool = False) -> Path:
        """Store ``other``'s ControlNet as variant ``name`` of the checkpoint at ``folder``
        (both must share this base)."""
        if other.controlnet is None or other.control_cfg is None:
            raise CheckpointError(f"variant {name!r}: the checkpoint has no ControlNet")
        if not self.shares_base(other, half=half):
            raise CheckpointError(f"variant {name!r}: it was trained on another base model")
        target = Path(folder) / "variants" / name
        config = {"format": FORMAT, "version": VERSION, "kind": "variant", "control": other.control_cfg.to_dict(), "meta": other.meta}
        with atomic_folder(target) as tmp:
            save_file(_weights("controlnet", other.controlnet, half), str(tmp / WEIGHTS), metadata={"format": FORMAT})
            (tmp / CONFIG).write_text(json.dumps(config, indent=2))
        return target

    def shares_base(self, other: Checkpoint, *, half: bool = False) -> bool:
        """Whether ``other`` has this checkpoint's base denoiser (a half-precision copy of it
        still counts as the same base when ``half``)."""
        mine, theirs = self.denoiser.state_dict(), other.denoiser.state_dict()
        tol = 1e-3 if half else 0.0
        return mine.keys() == theirs.keys() and all(torch.allclose(mine[k].float(), theirs[k].float(), atol=tol, rtol=tol) for k in mine)

    @staticmethod
    def variants(path: str | Path) -> list[str]:
        """Names of the variants stored with the checkpoint at ``path``."""
        folder = Path(path) / "variants"
        return sorted(p.name for p in folder.iterdir() if (p / CONFIG).is_file()) if folder.is_dir() else []

    @classmethod
    def load(cls, path: str | Path, *, variant: str | None = None, map_location: str = "cpu") -> Checkpoint:
        """Read a checkpoint folder (or the ``model.safetensors`` inside one); ``variant``
        swaps in one of its stored ControlNet variants."""
        path = Path(path)
        folder = path.parent if path.suffix == ".safetensors" else path
        if variant is not None:
            return cls._load_variant(folder, variant, map_location)
        config, tensors = read_weights_folder(
            folder, config_name=CONFIG, weights_name=WEIGHTS, fmt=FORMAT, version=VERSION, what="checkpoint", device=map_location
        )
        config_path, weights_path = folder / CONFIG, folder / WEIGHTS
        try:
            model_cfg = ModelConfig.from_dict(config["model"])
            control_cfg = ControlConfig.from_dict(config["control"]) if config.get("control") else None
        except (KeyError, TypeError, ValueError) as e:
            raise CheckpointError(f"{config_path}: bad model/control config: {e}") from None
        denoiser = MotionDenoiser(model_cfg)
        _load_part(denoiser, tensors, "denoiser", weights_path)
        controlnet = None
        if control_cfg is not None:
            controlnet = MotionControlNet(model_cfg, control_cfg, get_skeleton(model_cfg.skeleton).n_joints)
            _load_part(controlnet, tensors, "controlnet", weights_path)
        mean, std = feature_stats(tensors, model_cfg.feature_dim, weights_path)
        return cls(model_cfg, denoiser.eval(), mean, std, control_cfg, controlnet.eval() if controlnet else None, config.get("meta", {}))


    @classmethod
    def _load_variant(cls, folder: Path, variant: str, map_location: str) -> Checkpoint:
        base = cls.load(folder, map_location=map_location)
        vdir = folder / "variants" / variant
        if not (vdir / CONFIG).is_file() or not (vdir / WEIGHTS).is_file():
            known = cls.variants(folder)
            raise CheckpointError(f"{folder}: no variant {variant!r} (it has: {', '.join(known) or 'none'})")
        config = json.loads((vdir / CONFIG).read_text())
        try:
            control_cfg = ControlConfig.from_dict(config["control"])
        except (KeyError, TypeError, ValueError) as e:
            raise CheckpointError(f"{vdir / CONFIG}: bad control config: {e}") from None
        net = MotionControlNet(base.model_cfg, control_cfg, base.skeleton.n_joints)
        _load_part(net, load_file(str(vdir / WEIGHTS), device=map_location), "controlnet", vdir / WEIGHTS)
        meta = {**base.meta, "variant": variant, "variant_meta": config.get("meta", {})}
        return cls(base.model_cfg, base.denoiser, base.mean, base.std, control_cfg, net.eval(), meta)


def _weights(prefix: str, module: torch.nn.Module, half: bool) -> dict[str, torch.Tensor]:
    out = {}
    for k, v in module.state_dict().items():
        v = v.detach()
        if half and v.is_floating_point():
            v = v.half()
        out[f"{prefix}.{k}"] = v.contiguous()
    return out


def _load_part(module: torch.nn.Module, tensors: dict[str, torch.Tensor], prefix: str, where: Path) -> None:
    part = {k[len(prefix) + 1 :]: v for k, v in tensors.items() if k.startswith(prefix + ".")}
    load_checked(module, part, where, f"the {prefix} weights are of another architecture")
