"""How long a 60 s motion takes against one window, side by side in one run: the long-motion
issue's 60 s along a 30 m path with 10 keyframes and two texts, and one 196-frame window of the
same request.

    python -m benchmarks.long_motion [--steps 100] [--repeats 1]
"""

from __future__ import annotations

import argparse
import statistics
import time

from ikmo.generate import build_spec, parse_texts, with_texts
from ikmo.pipeline import GenerationOptions, IKMoPipeline
from ikmo.spec import MotionSpec


def request(length: int, texts: list[str], keyframes: int, path: float) -> MotionSpec:
    prompt, segments = parse_texts(texts)
    frames = [60 + (length - 120) * i // max(1, keyframes - 1) for i in range(keyframes)]
    kfs = [f"pose:{('arms-up', 't-pose')[i % 2]}@{f}" for i, f in enumerate(frames)]
    return with_texts(build_spec(prompt, trajectory=f"line:length={path}", length=length, keyframes=kfs), segments)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=1)
    args = ap.parse_args()
    pipe = IKMoPipeline.from_pretrained()
    opts = GenerationOptions(steps=args.steps)
    long_spec = request(1200, ["a person walks forward @0:600", "a person walks forward and waves @600:1200"], 10, 30.0)
    window_spec = request(196, ["a person walks forward"], 2, 4.9)  # the same speed and keyframe density
    times: dict[str, list[float]] = {"one window (196 frames)": [], "60 s (1200 frames)": []}
    for _ in range(args.repeats):
        for name, spec in zip(times, (window_spec, long_spec), strict=True):
            t0 = time.perf_counter()
            pipe.generate_spec(spec, options=opts)
            times[name].append(time.perf_counter() - t0)
    med = {k: statistics.median(v) for k, v in times.items()}
    for k, v in med.items():
        print(f"{k:>26}: {v:6.1f} s (median of {args.repeats})")
    print(f"{'ratio':>26}: {med['60 s (1200 frames)'] / med['one window (196 frames)']:6.2f}x")


if __name__ == "__main__":
    main()
