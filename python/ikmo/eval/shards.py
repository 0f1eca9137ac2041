"""Finished pieces of an evaluation kept on disk, so an interrupted run resumes where it
stopped. A shard holds the embeddings and per-motion metrics of a fixed set of motions of one
method and seed; its folder is named after everything that determines its content (model,
data, evaluator, protocol, method settings, the code that makes and measures the motions), so a
changed setting or build never reuses stale shards."""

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


PACKAGE = Path(__file__).resolve().parents[1]
#: Package parts that never shape a generated or measured motion: the presentation of results,
#: command lines, training, exports, the server and the viewer. Every other module is code a
#: shard depends on (when in doubt, a module stays in: a needless rerun costs minutes, a stale
#: shard a wrong number).
NOT_GENERATION = ("export/", "serve/", "train/", "agents/cli.py", "data/cli.py", "eval/cli.py", "eval/compare.py",
                  "eval/margins.py", "eval/publish.py", "eval/report.py", "eval/tables.py", "eval/train.py",
                  "cli.py", "edit_cli.py", "generate_cli.py", "kin_cli.py", "render.py", "viewer.py")


def code_fingerprint(package: Path = PACKAGE) -> str:
    """A short hash of the code that makes and measures an evaluation's motions: every Python
    module of the package but :data:`NOT_GENERATION`, and the Rust core's version. A changed
    finishing step or metric then reuses no shard made before it (a resumed run stays one
    build); a changed report, CLI or training script keeps them."""
    from ikmo import _kin

    h = hashlib.sha256(str(getattr(_kin, "__version__", "")).encode())
    for path in sorted(package.rglob("*.py")):
        rel = path.relative_to(package).as_posix()
        if rel.startswith(NOT_GENERATION):
            continue
        h.update(rel.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()[:16]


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
