"""A training set in one small file, for the GPU machine: ``ikmo data pack``.

The GPU machine gets the working tree (64 MiB in all) and no ``../shared``, no text-encoder
weights and no Rust toolchain. A pack holds what training reads, and nothing it would have to
compute there: the normalised features of whole clips in float16, every caption's text (the clip's own and those
written from its motion, ``ikmo data captions``) and its MiniLM embedding (float16), the feature statistics, and which clips it took. Clips are taken
round-robin over their first captions (so a size cap keeps the variety of the set rather than
its first files) until the cap is reached; the pack says how many of the split's clips and
frames it holds.

``MotionDataset.from_pack`` reads it back as the dataset training expects (captions with their
embeddings), bit for bit the float16 values written.
"""

from __future__ import annotations

import json
import os
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ikmo.errors import DataError
from ikmo.utils.atomic import atomic_path

if TYPE_CHECKING:
    from ikmo.data.dataset import MotionDataset
    from ikmo.text import TextEncoder

FORMAT = "ikmo-pack-1"
MIB = 1024 * 1024


@dataclass(frozen=True)
class PackReport:
    path: Path
    clips: int
    clips_in_split: int
    frames: int
    frames_in_split: int
    captions: int
    bytes: int


def _round_robin(ds: MotionDataset) -> list[int]:
    """Clip indices ordered so any prefix spreads over the first captions: one clip per
    caption group in turn, groups in order of first appearance."""
    groups: dict[str, list[int]] = defaultdict(list)
    for i in range(len(ds)):
        captions = ds.captions(i)
        groups[captions[0] if captions else ""].append(i)
    queues = list(groups.values())
    order: list[int] = []
    depth = 0
    while len(order) < len(ds):
        for q in queues:
            if depth < len(q):
                order.append(q[depth])
        depth += 1
    return order


def write_pack(ds: MotionDataset, out: str | os.PathLike[str], encoder: TextEncoder, *, max_mib: float = 30.0) -> PackReport:
    """Pack the clips of ``ds`` (its split) into ``out``, at most ``max_mib`` MiB; atomic."""
    import torch
    from safetensors.torch import save

    d = ds.skeleton.feature_dim
    per_frame = 2 * d
    budget = int(max_mib * MIB)
    order = _round_robin(ds)
    lengths = ds.lengths  # computed once: the property walks every item
    chosen: list[int] = []
    texts: dict[str, int] = {}
    used = 4 * 2 * d + 1024  # stats and headers
    for i in order:
        captions = ds.captions(i) + ds.generated_captions(i)
        new = [c for c in dict.fromkeys(captions) if c not in texts]
        cost = int(lengths[i]) * per_frame + len(new) * (2 * encoder.dim + 200) + 16
        if used + cost > budget:
            continue  # a shorter clip later may still fit
        used += cost
        chosen.append(i)
        for c in new:
            texts[c] = len(texts)
    if not chosen:
        raise DataError(f"pack: not one clip of {ds.root} [{ds.split}] fits in {max_mib} MiB")
    chosen.sort()
    motions = [ds.normalise(ds.raw_motion(i)).astype(np.float16) for i in chosen]
    offsets = np.cumsum([0] + [len(m) for m in motions]).astype(np.int64)
    caption_ids = [[texts[c] for c in ds.captions(i)] for i in chosen]
    caption_offsets = np.cumsum([0] + [len(c) for c in caption_ids]).astype(np.int64)
    generated_ids = [[texts[c] for c in ds.generated_captions(i)] for i in chosen]
    generated_offsets = np.cumsum([0] + [len(c) for c in generated_ids]).astype(np.int64)
    caption_list = sorted(texts, key=texts.get)  # type: ignore[arg-type]
    embeddings = encoder.encode(caption_list).float().numpy().astype(np.float16)
    tensors = {
        "features": torch.from_numpy(np.concatenate(motions)),
        "offsets": torch.from_numpy(offsets),
        "caption_ids": torch.from_numpy(np.array([c for ids in caption_ids for c in ids], dtype=np.int64)),
        "caption_offsets": torch.from_numpy(caption_offsets),
        "generated_ids": torch.from_numpy(np.array([c for ids in generated_ids for c in ids], dtype=np.int64)),
        "generated_offsets": torch.from_numpy(generated_offsets),
        "text_embeddings": torch.from_numpy(embeddings),
        "mean": torch.from_numpy(ds.mean.astype(np.float32)),
        "std": torch.from_numpy(ds.std.astype(np.float32)),
    }
    meta = {
        "format": FORMAT,
        "skeleton": ds.skeleton.name,
        "split": ds.split,
        "source": str(ds.root),
        "text_encoder": encoder.name,
        "max_frames": str(ds.max_frames),
        "ids": json.dumps([ds.ids[i] for i in chosen]),
        "captions": json.dumps(caption_list),
        "clips_in_split": str(len(ds)),
        "frames_in_split": str(int(lengths.sum())),
    }
    blob = save(tensors, metadata=meta)
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        tmp.write_bytes(blob)
    return PackReport(path, len(chosen), len(ds), int(offsets[-1]), int(lengths.sum()), len(caption_list), len(blob))


def read_pack(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The arrays and metadata of a pack, checked: a clear error for anything else."""
    from safetensors import SafetensorError, safe_open

    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: no such pack file (make one with `ikmo data pack`)")
    try:
        with safe_open(str(path), framework="numpy") as f:
            meta = f.metadata() or {}
            arrays = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118 (safe_open has no iterator)
    except (SafetensorError, OSError, ValueError) as e:
        raise DataError(f"{path}: not a readable safetensors pack ({e})") from None
    if meta.get("format") != FORMAT:
        raise DataError(f"{path}: format {meta.get('format')!r}, expected {FORMAT!r} (made by `ikmo data pack`)")
    missing = {"features", "offsets", "caption_ids", "caption_offsets", "generated_ids", "generated_offsets", "text_embeddings",
               "mean", "std"} - set(arrays)  # fmt: skip
    if missing:
        raise DataError(f"{path}: the pack lacks {sorted(missing)}")
    d = arrays["mean"].shape[0]
    if arrays["features"].ndim != 2 or arrays["features"].shape[1] != d:
        raise DataError(f"{path}: features have shape {arrays['features'].shape}, expected [frames, {d}]")
    if int(arrays["offsets"][-1]) != len(arrays["features"]) or len(arrays["caption_offsets"]) != len(arrays["offsets"]):
        raise DataError(f"{path}: offsets do not match the features and captions")
    return {"meta": meta, **arrays}
