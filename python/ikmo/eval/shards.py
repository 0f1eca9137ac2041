"""Finished pieces of an evaluation kept on disk, so an interrupted run resumes where it
stopped. A shard holds the embeddings and per-motion metrics of a fixed set of motions of one
method and seed; its folder is named after everything that determines its content (model,
data, evaluator, protocol, method settings), so a changed setting never reuses stale shards."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np

from ikmo.utils.atomic import atomic_path


def identity(parts: dict[str, Any]) -> str:
    """A short hash of what a shard's content depends on."""
    text = json.dumps(parts, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


class ShardStore:
    """``folder/<identity>/<name>.npz``; ``folder`` None keeps nothing."""

    def __init__(self, folder: Path | None, ident: str) -> None:
        self.dir = None if folder is None else Path(folder) / ident

    def load(self, name: str) -> dict[str, np.ndarray] | None:
        if self.dir is None:
            return None
        path = self.dir / f"{name}.npz"
        if not path.is_file():
            return None
        try:
            with np.load(path, allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        except (OSError, ValueError):
            return None  # a damaged file is made again

    def save(self, name: str, arrays: dict[str, np.ndarray]) -> None:
        if self.dir is None:
            return
        self.dir.mkdir(parents=True, exist_ok=True)
        with atomic_path(self.dir / f"{name}.npz") as tmp, open(tmp, "wb") as f:
            np.savez(f, **arrays)
