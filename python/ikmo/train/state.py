"""The optimizer state and step of a run, stored beside its checkpoint (safetensors + JSON)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load as load_bytes
from safetensors.torch import save as save_bytes

STATE_TENSORS = "train_state.safetensors"
STATE_JSON = "train_state.json"


def optimizer_to_files(optimizer: torch.optim.Optimizer, step: int, config: dict[str, Any]) -> dict[str, bytes]:
    """Serialise ``optimizer`` (tensors to safetensors, the rest to JSON) and the step."""
    state = optimizer.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, dict[str, Any]] = {}
    for pid, entry in state["state"].items():
        for key, value in entry.items():
            if isinstance(value, torch.Tensor):
                tensors[f"{pid}.{key}"] = value.detach().contiguous()
            else:
                scalars.setdefault(str(pid), {})[key] = value
    meta = {"step": step, "param_groups": state["param_groups"], "scalars": scalars, "config": config}
    return {STATE_TENSORS: save_bytes(tensors) if tensors else save_bytes({"_empty": torch.zeros(0)}), STATE_JSON: json.dumps(meta).encode()}


def load_optimizer_state(folder: Path, optimizer: torch.optim.Optimizer) -> tuple[int, dict[str, Any]]:
    """Restore ``optimizer`` from ``folder``; returns the step to continue from and the saved config."""
    meta = json.loads((folder / STATE_JSON).read_text())
    tensors = load_bytes((folder / STATE_TENSORS).read_bytes())
    state: dict[int, dict[str, Any]] = {}
    for name, value in tensors.items():
        if name == "_empty":
            continue
        pid, key = name.split(".", 1)
        state.setdefault(int(pid), {})[key] = value
    for pid, entry in meta["scalars"].items():
        state.setdefault(int(pid), {}).update(entry)
    optimizer.load_state_dict({"state": state, "param_groups": meta["param_groups"]})
    return int(meta["step"]), meta["config"]


def has_state(folder: Path) -> bool:
    return (folder / STATE_JSON).is_file() and (folder / STATE_TENSORS).is_file()
