"""Train / val / test by source take, deterministically.

Every clip of a take (its windows, its mirrored copy, another conversion of the same CMU
trial) lands in the take's split, so no take leaks across splits. Within each group
(e.g. a Bandai content × style pair, or a corpus folder) takes are ordered by a hash of
their id and cut by the split fractions, carrying rounding over from group to group so
small groups still add up to the overall fractions. HumanML3D's own proportions (80/5/15)
are the default.
"""

from __future__ import annotations

import hashlib
import math

DEFAULT_FRACTIONS = {"train": 0.80, "val": 0.05, "test": 0.15}


def _key(take: str, salt: str) -> str:
    return hashlib.sha256(f"{salt}\0{take}".encode()).hexdigest()


def assign_splits(
    groups: dict[str, str], fractions: dict[str, float] | None = None, salt: str = "ikmo-splits-v1"
) -> dict[str, str]:
    """``{take: group}`` → ``{take: split}``."""
    fractions = dict(fractions or DEFAULT_FRACTIONS)
    total = sum(fractions.values())
    if not fractions or any(v < 0 for v in fractions.values()) or not math.isclose(total, 1.0, abs_tol=1e-6):
        raise ValueError(f"split fractions must be non-negative and sum to 1, got {fractions}")
    by_group: dict[str, list[str]] = {}
    for take, group in groups.items():
        by_group.setdefault(group, []).append(take)
    # The rarer splits are filled first, from the start of each group's hash order.
    order = sorted((s for s in fractions if s != "train"), key=lambda s: fractions[s])
    carry = dict.fromkeys(order, 0.0)
    out: dict[str, str] = {}
    for group in sorted(by_group):
        takes = sorted(by_group[group], key=lambda t: _key(t, salt))
        pos = 0
        for split in order:
            want = len(takes) * fractions[split] + carry[split]
            n = min(math.floor(want + 1e-9), len(takes) - pos)
            carry[split] = want - n
            for t in takes[pos : pos + n]:
                out[t] = split
            pos += n
        for t in takes[pos:]:
            out[t] = "train" if "train" in fractions else order[-1]
    return out
