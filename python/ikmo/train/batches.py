"""Deterministic batches: the batch of step ``s`` depends only on (seed, s, rank), so a
resumed run sees exactly the batches the uninterrupted run would have seen, whatever the
number of DataLoader workers."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch.utils.data import Dataset

from ikmo.data.dataset import MotionDataset
from ikmo.data.retime import retime_features


@dataclass(frozen=True)
class Sharding:
    """This process's place among ``world`` processes."""

    rank: int = 0
    world: int = 1


class StepBatches(Dataset):
    """Item ``s`` is the (local) batch of training step ``s``: motions cropped as the field
    does, one random caption each (with ``generated_share``, that often one of the captions
    written from the motion, where the clip has them), normalised, zero-padded to the batch's
    longest."""

    def __init__(
        self, ds: MotionDataset, batch_size: int, seed: int, sharding: Sharding, start: int, steps: int, generated_share: float = 0.0,
        speed: tuple[float, float] | None = None, speed_share: float = 0.5,
    ) -> None:
        if batch_size % sharding.world:
            raise ValueError(f"batch_size {batch_size} must be divisible by the {sharding.world} processes")
        self.ds = ds
        self.batch_size = batch_size
        self.seed = seed
        self.sharding = sharding
        self.start = start
        self.steps = steps
        self.generated_share = generated_share  # how often a clip's caption is one written from its motion
        self.speed = speed  # (lo, hi) speed factors of the speed augmentation; None: off
        self.speed_share = speed_share  # how often a clip is re-timed

    def __len__(self) -> int:
        return max(0, self.steps - self.start)

    def _epoch(self, epoch: int) -> np.ndarray:
        """The batches ``[n_batches, batch_size]`` of one epoch: a random permutation cut into
        pools of 16 batches, each pool sorted by length (so batches pad little), batch order
        shuffled again. Depends only on (seed, epoch)."""
        if getattr(self, "_cached", (None,))[0] == epoch:
            return self._cached[1]
        rng = np.random.default_rng([self.seed, epoch])
        n, bs = len(self.ds), self.batch_size
        order = rng.permutation(n)
        if n < bs:
            order = np.resize(order, bs)
        usable = len(order) // bs * bs
        order = order[:usable]
        lengths = self.ds.lengths[order]
        pool = 16 * bs
        for start in range(0, usable, pool):
            chunk = slice(start, min(start + pool, usable))
            order[chunk] = order[chunk][np.argsort(lengths[chunk], kind="stable")]
        batches = order.reshape(-1, bs)[rng.permutation(usable // bs)]
        self._cached = (epoch, batches)
        return batches

    def indices(self, step: int) -> np.ndarray:
        """Dataset indices of the global batch of ``step``."""
        per_epoch = max(1, len(self.ds) // self.batch_size)
        epoch, pos = divmod(step, per_epoch)
        return self._epoch(epoch)[pos]

    def __getitem__(self, i: int) -> dict:
        step = self.start + i
        mine = self.indices(step)[self.sharding.rank :: self.sharding.world]
        items = []
        for index in mine:
            rng = np.random.default_rng([self.seed, step, int(index)])
            raw = self.ds.raw_motion(int(index))
            captions = self.ds.captions(int(index))
            caption = captions[int(rng.integers(len(captions)))]
            if self.generated_share > 0 and rng.random() < self.generated_share:
                generated = self.ds.generated_captions(int(index))
                caption = generated[int(rng.integers(len(generated)))] if generated else caption
            if self.speed is not None and self.speed_share > 0 and rng.random() < self.speed_share:
                factor = math.exp(rng.uniform(math.log(self.speed[0]), math.log(self.speed[1])))
                raw = retime_features(raw, factor, self.ds.skeleton)
            m = self.ds.crop_length(len(raw), rng)
            begin = int(rng.integers(0, len(raw) - m + 1))
            items.append((self.ds.normalise(raw[begin : begin + m]).astype(np.float32), caption))
        t_max = max(len(m) for m, _ in items)
        motion = torch.zeros(len(items), t_max, self.ds.mean.shape[0])
        mask = torch.zeros(len(items), t_max, dtype=torch.bool)
        for k, (m, _) in enumerate(items):
            motion[k, : len(m)] = torch.from_numpy(m)
            mask[k, : len(m)] = True
        return {"step": step, "motion": motion, "mask": mask, "length": mask.sum(1), "caption": [c for _, c in items]}
