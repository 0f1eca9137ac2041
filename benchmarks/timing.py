"""The timing rules every benchmark uses.

``median_time``: warm up once, then the median of ``repeat`` runs. ``side_by_side``: several
contenders interleaved round by round, so a slow spell of a noisy machine (another tenant, a
frequency drop) lands on all of them instead of on whichever ran then, and their ratios come
from the same rounds.

Within a round each contender runs a block of calls lasting at least ``block_s`` seconds (and
at least three calls), and the round keeps the block's median: the steady state of the loops
that call these kernels (a sampler's guidance steps, an evaluation's batches). On this VM the
first few milliseconds of multi-threaded work after a single-threaded stretch run 2-5x slower
(the idle vCPU is woken, the caches refilled after the other contender's temporaries); that
says more about the machine than about the code, and the block median skips it.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable


def median_time(fn: Callable[[], object], repeat: int) -> float:
    """Median wall seconds of ``fn`` over ``repeat`` runs after one warm-up run (page cache,
    shader cache, lazy initialisation)."""
    fn()
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def side_by_side(
    contenders: dict[str, Callable[[], object]], repeat: int, *, block_s: float = 0.1
) -> dict[str, list[float]]:
    """Per contender, the median wall seconds of its block of calls in each of ``repeat``
    rounds (after one warm-up call each). Rounds start from a different contender each time,
    so none always runs right after the same neighbour."""
    names = list(contenders)
    for fn in contenders.values():
        fn()
    times: dict[str, list[float]] = {name: [] for name in names}
    for r in range(repeat):
        for i in range(len(names)):
            name = names[(r + i) % len(names)]
            calls: list[float] = []
            while len(calls) < 3 or sum(calls) < block_s:
                start = time.perf_counter()
                contenders[name]()
                calls.append(time.perf_counter() - start)
            times[name].append(statistics.median(calls))
    return times


def median_ratio(slow: list[float], fast: list[float]) -> float:
    """Median over rounds of ``slow / fast``: the speed-up measured within each round."""
    return statistics.median(s / f for s, f in zip(slow, fast, strict=True))
