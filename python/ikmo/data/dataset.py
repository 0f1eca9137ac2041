"""HumanML3D / KIT-ML folders as a torch ``Dataset``, read by the field's rules.

Those rules (text-to-motion's ``Text2MotionDatasetV2``, used by MDM and OmniControl): a
motion is kept when ``min_frames <= T < max_frames + unit_length`` (40 ≤ T < 200 for
HumanML3D, 24 for KIT); each caption line with a start/end makes its own item from that
sub-clip; every access picks one caption at random and a random window whose length is a
multiple of ``unit_length`` (one time in three one unit shorter); features are normalised
with the folder's ``Mean.npy``/``Std.npy``. Items are not padded: :func:`collate_motions`
pads a batch and returns the mask. What the field drops silently is listed in
``ds.skipped`` with the reason, and summarised in one warning.
"""

from __future__ import annotations

import json
import os
import re
import warnings
from collections import Counter
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from torch.utils.data import Dataset

from ikmo.data import layout
from ikmo.data.texts import Caption, parse_line
from ikmo.errors import DataError, ShapeError
from ikmo.skeleton import Skeleton, for_feature_dim

Crop = Literal["field", "floor", "none"]


def _load_stat(path: Path) -> np.ndarray:
    try:
        arr = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as e:
        raise DataError(f"{path}: not a readable .npy array ({e})") from None
    if arr.ndim != 1 or not np.issubdtype(arr.dtype, np.floating):
        raise DataError(f"{path}: expected a 1-D float array, got shape {arr.shape} and dtype {arr.dtype}")
    if not np.all(np.isfinite(arr)):
        raise DataError(f"{path}: holds NaN or infinity")
    return arr.astype(np.float32)


class MotionDataset(Dataset):
    """Items ``{"motion": [T, D] normalised, "length", "caption", "tokens", "id"}`` of one split."""

    def __init__(
        self,
        root: str | os.PathLike[str],
        split: str = "train",
        *,
        max_frames: int = 196,
        min_frames: int | None = None,
        unit_length: int = 4,
        seed: int | None = None,
        crop: Crop = "field",
        strict: bool = False,
        warn: bool = True,
    ):
        if unit_length < 1 or max_frames < unit_length:
            raise ShapeError(f"need 1 <= unit_length <= max_frames, got {unit_length} and {max_frames}")
        if crop not in ("field", "floor", "none"):
            raise ValueError(f"crop must be 'field', 'floor' or 'none', got {crop!r}")
        self.root = layout.check_folder(root, split)
        self.split = split
        self.mean = _load_stat(self.root / layout.MEAN_FILE)
        self.std = _load_stat(self.root / layout.STD_FILE)
        if self.mean.shape != self.std.shape:
            raise DataError(f"{self.root}: Mean.npy has shape {self.mean.shape} but Std.npy has {self.std.shape}")
        if not np.all(self.std > 0):
            raise DataError(f"{self.root / layout.STD_FILE}: {int(np.sum(self.std <= 0))} entries are not positive")
        try:
            self.skeleton: Skeleton = for_feature_dim(int(self.mean.shape[0]))
        except ShapeError:
            raise DataError(
                f"{self.root / layout.MEAN_FILE}: {self.mean.shape[0]} dims fit no known skeleton "
                "(263 HumanML3D, 251 KIT-ML)"
            ) from None
        self.fps = float(self.skeleton.fps)
        self.max_frames = max_frames
        self.min_frames = min_frames if min_frames is not None else (24 if self.skeleton.name == "kit" else 40)
        self.unit_length = unit_length
        self.crop: Crop = crop
        self.seed = seed
        self.strict = strict
        self.skipped: list[tuple[str, str]] = []
        self.text_embeddings: dict[str, torch.Tensor] | None = None  # a pack's caption embeddings ...
        self.text_encoder: str | None = None  # ... and the encoder that made them
        self._items: list[tuple[str, np.ndarray, list[Caption]]] = []
        self._rng_owner: tuple[int, int] | None = None
        self._rng: np.random.Generator | None = None
        self._load(layout.read_split(self.root / f"{split}.txt"))
        if warn and self.skipped:
            reasons = Counter(re.sub(r"\S*\d\S*", "#", r)[:70] for _, r in self.skipped)
            top = "; ".join(f"{n}× {r}" for r, n in reasons.most_common(3))
            warnings.warn(
                f"{self.root} [{split}]: skipped {len(self.skipped)} item(s), see .skipped ({top})", stacklevel=2
            )
        if not self._items:
            raise DataError(f"{self.root}: split {split!r} has no usable motion ({len(self.skipped)} skipped)")

    @classmethod
    def from_pack(cls, path: str | os.PathLike[str], *, unit_length: int = 4, crop: Crop = "field") -> MotionDataset:
        """The dataset held in an ``ikmo data pack`` file (``ikmo.data.pack``): its clips, their
        captions, and the captions' text embeddings in ``text_embeddings``."""
        from ikmo.data.pack import read_pack
        from ikmo.skeleton import get_skeleton

        pack = read_pack(path)
        meta = pack["meta"]
        self = cls.__new__(cls)
        self.root = Path(path)
        self.split = meta["split"]
        self.mean, self.std = pack["mean"].astype(np.float32), pack["std"].astype(np.float32)
        self.skeleton = get_skeleton(meta["skeleton"])
        self.fps = float(self.skeleton.fps)
        self.max_frames = int(meta["max_frames"])
        self.min_frames = 24 if self.skeleton.name == "kit" else 40
        self.unit_length, self.crop, self.seed, self.strict = unit_length, crop, None, False
        self.skipped = []
        self._rng_owner, self._rng = None, None
        ids, texts = json.loads(meta["ids"]), json.loads(meta["captions"])
        off, cap_off, cap_ids = pack["offsets"], pack["caption_offsets"], pack["caption_ids"]
        features = pack["features"].astype(np.float32) * self.std + self.mean
        self._items = [
            (ids[i], features[off[i] : off[i + 1]], [Caption(texts[c]) for c in cap_ids[cap_off[i] : cap_off[i + 1]]])
            for i in range(len(ids))
        ]
        gen_off, gen_ids = pack["generated_offsets"], pack["generated_ids"]
        self._generated = {i: [texts[c] for c in gen_ids[gen_off[i] : gen_off[i + 1]]] for i in range(len(ids))}
        self.text_embeddings = dict(zip(texts, torch.from_numpy(pack["text_embeddings"].astype(np.float32)), strict=True))
        self.text_encoder = meta["text_encoder"]
        return self

    # --- loading -------------------------------------------------------------------------------

    def _skip(self, name: str, reason: str) -> None:
        if self.strict:
            raise DataError(f"{self.root}: {name}: {reason}")
        self.skipped.append((name, reason))

    def _length_ok(self, n: int) -> bool:
        return self.min_frames <= n < self.max_frames + self.unit_length

    def _load(self, ids: list[str]) -> None:
        d = self.skeleton.feature_dim
        upper = self.max_frames + self.unit_length
        for name in ids:
            mpath = self.root / layout.MOTION_DIR / f"{name}.npy"
            tpath = self.root / layout.TEXT_DIR / f"{name}.txt"
            if not mpath.is_file():
                self._skip(name, f"no motion file {layout.MOTION_DIR}/{name}.npy")
                continue
            try:
                motion = np.load(mpath, allow_pickle=False)
            except (OSError, ValueError) as e:
                self._skip(name, f"{layout.MOTION_DIR}/{name}.npy is not a readable .npy array ({e})")
                continue
            if motion.ndim != 2 or motion.shape[1] != d:
                self._skip(name, f"motion has shape {motion.shape}, expected [T, {d}] like Mean.npy")
                continue
            if not np.all(np.isfinite(motion)):
                self._skip(name, "motion holds NaN or infinity")
                continue
            motion = motion.astype(np.float32, copy=False)
            if not tpath.is_file():
                self._skip(name, f"no caption file {layout.TEXT_DIR}/{name}.txt")
                continue
            whole: list[Caption] = []
            subs = 0
            bad_lines = 0
            for lineno, line in enumerate(tpath.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
                if not line.strip():
                    continue
                try:
                    cap = parse_line(line, f"{layout.TEXT_DIR}/{name}.txt", lineno)
                except DataError as e:
                    self._skip(name, str(e))
                    bad_lines += 1
                    continue
                if cap.whole:
                    whole.append(cap)
                    continue
                a, b = int(cap.start * self.fps), int(cap.end * self.fps)
                sub = motion[a:b]
                sub_id = f"{name}@{cap.start:g}-{cap.end:g}"
                subs += 1
                if self._length_ok(len(sub)):
                    self._items.append((sub_id, sub, [cap]))
                else:
                    self._skip(sub_id, f"length {len(sub)} frames outside [{self.min_frames}, {upper})")
            if whole:
                if self._length_ok(len(motion)):
                    self._items.append((name, motion, whole))
                else:
                    self._skip(name, f"length {len(motion)} frames outside [{self.min_frames}, {upper})")
            elif not subs and not bad_lines:
                self._skip(name, f"no caption in {layout.TEXT_DIR}/{name}.txt")

    # --- access --------------------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self._items)

    def __repr__(self) -> str:
        return (
            f"MotionDataset({str(self.root)!r}, split={self.split!r}: {len(self)} items, "
            f"{self.skeleton.name}, {len(self.skipped)} skipped)"
        )

    @property
    def ids(self) -> list[str]:
        return [i[0] for i in self._items]

    @property
    def lengths(self) -> np.ndarray:
        return np.array([len(i[1]) for i in self._items])

    def _generator(self) -> np.random.Generator:
        """One generator per worker process: seeded from ``seed`` and the DataLoader's worker
        seed, so workers never repeat each other's crops."""
        info = torch.utils.data.get_worker_info()
        owner = (os.getpid(), info.id if info is not None else -1)
        if self._rng is None or self._rng_owner != owner:
            if info is not None:
                entropy = [info.seed] if self.seed is None else [self.seed, info.seed]
                self._rng = np.random.default_rng(entropy)
            else:
                self._rng = np.random.default_rng(self.seed)
            self._rng_owner = owner
        return self._rng

    def crop_length(self, n: int, rng: np.random.Generator) -> int:
        if self.crop == "none":
            return min(n, self.max_frames)
        unit = self.unit_length
        m = min(n, self.max_frames) // unit * unit
        if self.crop == "field" and unit < 10 and rng.integers(3) == 2 and m - unit >= unit:
            m -= unit
        return max(m, min(n, unit))

    def __getitem__(self, index: int) -> dict[str, Any]:
        return self.draw(index, self._generator())

    def draw(self, index: int, rng: np.random.Generator) -> dict[str, Any]:
        """The item with its caption and window drawn by ``rng`` (evaluation seeds each item
        on its own, so a draw does not depend on which items came before it)."""
        name, motion, captions = self._items[index]
        cap = captions[int(rng.integers(len(captions)))]
        m = self.crop_length(len(motion), rng)
        start = int(rng.integers(0, len(motion) - m + 1))
        window = (motion[start : start + m] - self.mean) / self.std
        return {
            "motion": torch.from_numpy(np.ascontiguousarray(window, dtype=np.float32)),
            "length": m,
            "caption": cap.text,
            "tokens": list(cap.tokens),
            "id": name,
        }

    def raw_motion(self, index: int) -> np.ndarray:
        """The item's whole motion, de-normalised (the features as stored)."""
        return self._items[index][1].copy()

    def captions(self, index: int) -> list[str]:
        return [c.text for c in self._items[index][2]]

    def generated_captions(self, index: int) -> list[str]:
        """Captions written from the motion (``texts_generated/``, ``ikmo data captions``) for a
        whole-clip item; none for a sub-clip item or a clip without such a file."""
        cache = self.__dict__.setdefault("_generated", {})
        if index not in cache:
            name = self._items[index][0]
            path = self.root / layout.GENERATED_TEXT_DIR / f"{name}.txt"
            texts: list[str] = []
            if "@" not in name and path.is_file():
                from ikmo.data.texts import read_captions

                texts = [c.text for c in read_captions(path)]
            cache[index] = texts
        return cache[index]

    def normalise(self, features: np.ndarray | torch.Tensor) -> np.ndarray | torch.Tensor:
        if isinstance(features, torch.Tensor):
            return (features - torch.from_numpy(self.mean)) / torch.from_numpy(self.std)
        return (np.asarray(features) - self.mean) / self.std

    def denormalise(self, motion: np.ndarray | torch.Tensor) -> np.ndarray | torch.Tensor:
        if isinstance(motion, torch.Tensor):
            return motion * torch.from_numpy(self.std).to(motion) + torch.from_numpy(self.mean).to(motion)
        return np.asarray(motion) * self.std + self.mean


def collate_motions(batch: list[dict[str, Any]], pad_to: int | None = None) -> dict[str, Any]:
    """Stack items, zero-padding motions to the longest (or ``pad_to``) frames."""
    if not batch:
        raise ShapeError("collate_motions: empty batch")
    lengths = [int(b["length"]) for b in batch]
    t_max = max(lengths) if pad_to is None else int(pad_to)
    if t_max < max(lengths):
        raise ShapeError(f"collate_motions: pad_to={pad_to} is shorter than the longest item ({max(lengths)} frames)")
    dim = int(batch[0]["motion"].shape[-1])
    motion = torch.zeros((len(batch), t_max, dim), dtype=torch.float32)
    mask = torch.zeros((len(batch), t_max), dtype=torch.bool)
    for i, b in enumerate(batch):
        m = b["motion"]
        if m.shape[-1] != dim:
            raise ShapeError(f"collate_motions: item {i} has {m.shape[-1]} feature dims, item 0 has {dim}")
        motion[i, : lengths[i]] = m[: lengths[i]]
        mask[i, : lengths[i]] = True
    return {
        "motion": motion,
        "mask": mask,
        "length": torch.tensor(lengths, dtype=torch.long),
        "caption": [b["caption"] for b in batch],
        "tokens": [b.get("tokens", []) for b in batch],
        "id": [b["id"] for b in batch],
    }
