"""Reading the folders ikmo stores weights in: a ``config.json`` with a format tag and version,
beside a safetensors file. One place checks both, so every kind of checkpoint fails the same
clear way."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file

from ikmo.errors import CheckpointError


def read_weights_folder(
    folder: Path, *, config_name: str, weights_name: str, fmt: str, version: int, what: str, device: str = "cpu"
) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    """``(config, tensors)`` of ``folder``, or a :class:`CheckpointError` naming the file at fault."""
    if not folder.exists():
        raise CheckpointError(f"{folder}: no such {what}")
    config_path, weights_path = folder / config_name, folder / weights_name
    for p in (config_path, weights_path):
        if not p.is_file():
            raise CheckpointError(f"{folder}: not an ikmo {what} (missing {p.name})")
    try:
        config = json.loads(config_path.read_text())
    except json.JSONDecodeError as e:
        raise CheckpointError(f"{config_path}: not valid JSON ({e})") from None
    if not isinstance(config, dict) or config.get("format") != fmt:
        got = config.get("format") if isinstance(config, dict) else type(config).__name__
        raise CheckpointError(f"{config_path}: format is {got!r}, expected {fmt!r}")
    if config.get("version", 0) > version:
        raise CheckpointError(f"{config_path}: version {config['version']} is newer than this ikmo reads ({version})")
    try:
        tensors = load_file(str(weights_path), device=device)
    except Exception as e:  # safetensors raises its own error types
        raise CheckpointError(f"{weights_path}: cannot read safetensors ({e})") from None
    return config, tensors


def feature_stats(tensors: dict[str, torch.Tensor], dim: int, where: Path) -> tuple[torch.Tensor, torch.Tensor]:
    """The ``stats.mean``/``stats.std`` pair stored with the weights, checked against ``dim``."""
    if "stats.mean" not in tensors or "stats.std" not in tensors:
        raise CheckpointError(f"{where}: missing the feature statistics (stats.mean/stats.std)")
    mean, std = tensors["stats.mean"], tensors["stats.std"]
    if mean.shape != (dim,) or std.shape != (dim,):
        raise CheckpointError(f"{where}: statistics have shape {tuple(mean.shape)}, expected ({dim},)")
    return mean.float(), std.float()


def load_checked(module: torch.nn.Module, state: dict[str, torch.Tensor], where: Path, what: str) -> None:
    """Load ``state`` into ``module`` after checking names and shapes, so a foreign or damaged
    file fails with the tensor that does not fit (``what`` says which part of which file kind);
    floating-point tensors are cast to the module's dtypes."""
    expected = module.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    wrong = sorted(k for k in set(state) & set(expected) if tuple(state[k].shape) != tuple(expected[k].shape))
    if missing or unexpected or wrong:
        details = []
        if missing:
            details.append(f"missing {missing[:4]}{'...' if len(missing) > 4 else ''}")
        if unexpected:
            details.append(f"unexpected {unexpected[:4]}{'...' if len(unexpected) > 4 else ''}")
        if wrong:
            k = wrong[0]
            details.append(f"{k} has shape {tuple(state[k].shape)}, expected {tuple(expected[k].shape)}")
        raise CheckpointError(f"{where}: {what} ({'; '.join(details)})")
    module.load_state_dict({k: v.to(expected[k].dtype) if v.is_floating_point() else v for k, v in state.items()})
