"""Sharding an evaluation over ``torchrun`` ranks: each rank generates its share of the shards
and rank 0 gathers them. A shard's content depends on its motions alone (each motion has its
own seed; the denoiser runs one motion at a time), so N ranks give the numbers of one."""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Ranks:
    rank: int = 0
    world: int = 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    def mine(self, index: int) -> bool:
        """Whether shard ``index`` is this rank's (round robin)."""
        return index % self.world == self.rank


def from_environment(device: str) -> tuple[Ranks, str]:
    """The ranks ``torchrun`` set up (``RANK``/``WORLD_SIZE``), with the process group joined
    (gloo on CPU, NCCL on GPUs), and the device this rank uses (``cuda`` → ``cuda:LOCAL_RANK``)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return Ranks(), device
    import torch.distributed as dist

    rank = int(os.environ["RANK"])
    if device == "cuda":
        device = f"cuda:{int(os.environ.get('LOCAL_RANK', rank))}"
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.startswith("cuda") else "gloo")
    return Ranks(rank, world), device


def gather(obj: Any, ranks: Ranks) -> list[Any]:
    """Every rank's ``obj``, in rank order (on every rank)."""
    if ranks.world == 1:
        return [obj]
    import torch.distributed as dist

    out: list[Any] = [None] * ranks.world
    dist.all_gather_object(out, obj)
    return out
