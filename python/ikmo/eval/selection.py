"""Which test motions an evaluation draws, and how R-precision batches are built.

* **Takes.** A take is one recording: its clips, their mirrors and its HumanML3D sub-captions
  are not independent samples, so a protocol draws at most one item per take. Our converter
  records each clip's take, source and content group in ``convert_report.json``; for other
  folders (HumanML3D, KIT) the take is the id without the mirror prefix ``M`` and the
  ``@start-end`` caption span, and every item belongs to one source.
* **Strata.** The takes are shared out over the sources in proportion to how many takes each
  source has (largest remainder, at least one each), so a small sample keeps the split's mix.
* **Content.** R-precision batches hold pairs of distinct *content*: Bandai-style sources group
  captions by their content label (``raise-up-right-hand/feminine``, with left and right
  swapped on a mirrored clip), other sources by the clip's description. Two pairs with the
  same label (or a paraphrase of it) in one batch would make a right answer count as wrong.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class ItemInfo:
    """Where one dataset item comes from."""

    id: str
    take: str
    source: str
    content: str


def _swap_sides(text: str) -> str:
    swap = {"left": "right", "right": "left"}
    return re.sub(r"left|right", lambda m: swap[m.group(0)], text)


def _base_id(item_id: str) -> str:
    return item_id.split("@", 1)[0]


def item_infos(data: Path, ids: list[str], captions: list[list[str]]) -> list[ItemInfo]:
    """The take, source and content of each item (``captions``: each item's caption texts)."""
    clips: dict[str, dict] = {}
    report = Path(data) / "convert_report.json"
    if report.is_file():
        try:
            doc = json.loads(report.read_text(encoding="utf-8"))
            clips = {c["id"]: c for f in doc.get("files", []) for c in f.get("clips", []) if "id" in c}
        except (json.JSONDecodeError, TypeError, KeyError):
            clips = {}
    bases = {_base_id(i) for i in ids}
    out = []
    for item_id, caps in zip(ids, captions, strict=True):
        base = _base_id(item_id)
        clip = clips.get(base)
        description = sorted(caps)[0] if caps else base
        if clip is None:
            take = base[1:] if base.startswith("M") and base[1:] in bases else base
            out.append(ItemInfo(item_id, take, "all", description))
            continue
        take = str(clip.get("take") or base)
        source = take.split(":", 1)[0] if ":" in take else str(clip.get("group") or "all")
        group = str(clip.get("group") or "")
        label = _swap_sides(group) if clip.get("mirrored") else group
        content = label if "/" in group else description  # a content label (Bandai: action/style)
        out.append(ItemInfo(item_id, take, source, content))
    return out


def _shares(counts: dict[str, int], n: int) -> dict[str, int]:
    """``n`` shared out in proportion to ``counts`` (largest remainder, at least 1 each when
    ``n`` allows, never more than a source has)."""
    total = sum(counts.values())
    keys = sorted(counts)
    exact = {k: n * counts[k] / total for k in keys}
    share = {k: min(counts[k], int(exact[k])) for k in keys}
    if n >= len(keys):
        for k in keys:
            share[k] = max(share[k], 1)
    for k in sorted(keys, key=lambda k: (-(exact[k] - int(exact[k])), k)):
        if sum(share.values()) >= n:
            break
        if share[k] < counts[k]:
            share[k] += 1
    while sum(share.values()) > n:  # the minimum of 1 each overshot: trim the largest
        k = max(keys, key=lambda k: (share[k], k))
        share[k] -= 1
    return share


def stratified_items(infos: list[ItemInfo], n: int | None, seed: int) -> list[int]:
    """``n`` item indices, at most one per take, stratified by source (sorted). ``None`` or an
    ``n`` of at least the number of items: every item (the full protocol)."""
    if n is None or n >= len(infos):
        return list(range(len(infos)))
    rng = np.random.default_rng([seed, 4242])
    takes: dict[str, dict[str, list[int]]] = {}
    for i, info in enumerate(infos):
        takes.setdefault(info.source, {}).setdefault(info.take, []).append(i)
    share = _shares({s: len(t) for s, t in takes.items()}, min(n, sum(len(t) for t in takes.values())))
    chosen = []
    for source in sorted(takes):
        names = sorted(takes[source])
        for k in rng.permutation(len(names))[: share[source]]:
            members = takes[source][names[int(k)]]
            chosen.append(members[int(rng.integers(len(members)))])
    return sorted(chosen)


def content_batches(keys: list[str], rng: np.random.Generator, size: int) -> list[list[int]]:
    """Batches of ``size`` positions whose ``keys`` differ within a batch: positions in a
    random order, each put into the first batch without its key. Positions that fit in no full
    batch are left out (as the field drops a last incomplete batch); fewer than ``size``
    distinct keys in all give one batch of the distinct ones."""
    if size < 2:
        raise ValueError(f"R-precision batch: need at least 2 pairs, got {size}")
    batches: list[list[int]] = []
    seen: list[set[str]] = []
    for p in rng.permutation(len(keys)):
        key = keys[int(p)]
        for b, s in zip(batches, seen, strict=True):
            if len(b) < size and key not in s:
                b.append(int(p))
                s.add(key)
                break
        else:
            batches.append([int(p)])
            seen.append({key})
    full = [b for b in batches if len(b) == size]
    if full:
        return full
    largest = max(batches, key=len)
    return [largest] if len(largest) >= 2 else []


def content_batch_draws(keys: list[str], rng: np.random.Generator, size: int, draws: int) -> list[list[int]]:
    """``draws`` batches of ``size`` distinct-content positions, each the first batch that
    :func:`content_batches` forms from a fresh random order. A sample whose contents repeat
    (a take-disjoint draw of a label-like corpus) forms only one or two disjoint batches;
    repeated draws let every pair be judged, each time among other distinct contents."""
    out = []
    for _ in range(max(1, draws)):
        first = content_batches(keys, rng, size)
        if first:
            out.append(first[0])
    return out
