"""How long a 60 s motion takes against one window, side by side in one run: the long-motion
issue's 60 s along a 30 m path with 10 keyframes and two texts, and one 196-frame window of the
same request. Then how it moves:

* **Seams.** Mean joint speed and jerk in a ±10-frame window at each seam, as a ratio to the
  median of the same windows over the rest of the motion; and, for the 0.8–1.2× band, how often
  windows that are *not* seams fall outside it: in the generated motion and in real test
  clips (each clip's windows against that clip's own median), so the band is judged against
  what real motion does.
* **Foot skating** of the 60 s motion (non-overlapping 196-frame pieces) against the real
  walking clips of the test split (captions with "walk"), 95 % bootstrap intervals, the
  difference judged against the evaluation's margin.

    python -m benchmarks.long_motion [--steps 100] [--repeats 1] [--no-quality]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
import warnings

import numpy as np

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
    ap.add_argument("--no-quality", dest="quality", action="store_false", help="timing only")
    args = ap.parse_args()
    pipe = IKMoPipeline.from_pretrained()
    opts = GenerationOptions(steps=args.steps)
    long_spec = request(1200, ["a person walks forward @0:600", "a person walks forward and waves @600:1200"], 10, 30.0)
    window_spec = request(196, ["a person walks forward"], 2, 4.9)  # the same speed and keyframe density
    times: dict[str, list[float]] = {"one window (196 frames)": [], "60 s (1200 frames)": []}
    long_motion = None
    for _ in range(args.repeats):
        for name, spec in zip(times, (window_spec, long_spec), strict=True):
            t0 = time.perf_counter()
            got = pipe.generate_spec(spec, options=opts)[0]
            times[name].append(time.perf_counter() - t0)
            long_motion = got if spec is long_spec else long_motion
    med = {k: statistics.median(v) for k, v in times.items()}
    for k, v in med.items():
        print(f"{k:>26}: {v:6.1f} s (median of {args.repeats})")
    print(f"{'ratio':>26}: {med['60 s (1200 frames)'] / med['one window (196 frames)']:6.2f}x")
    if args.quality and long_motion is not None:
        quality(pipe, long_motion)


HALF = 10  # frames each side of a seam
BAND = (0.8, 1.2)


def speed_and_jerk(joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame mean joint speed (m/frame) and jerk (m/frame³)."""
    j = np.asarray(joints, np.float64)
    return np.linalg.norm(np.diff(j, axis=0), axis=-1).mean(-1), np.linalg.norm(np.diff(j, 3, axis=0), axis=-1).mean(-1)


def window_means(x: np.ndarray, centres) -> np.ndarray:
    return np.array([x[c - HALF : c + HALF].mean() for c in centres])


def outside_band(x: np.ndarray, centres: list[int]) -> tuple[int, int]:
    """How many of the windows at ``centres`` fall outside BAND × the median of all of them."""
    means = window_means(x, centres)
    ratio = means / np.median(means)
    return int(((ratio < BAND[0]) | (ratio > BAND[1])).sum()), len(means)


def real_test_clips(pipe):
    from ikmo.data.dataset import MotionDataset
    from ikmo.eval.runner import default_data_for, draw_sample
    from ikmo.pipeline import default_checkpoint_path

    data = default_data_for(pipe.ckpt.meta, default_checkpoint_path())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = MotionDataset(data, "test", seed=0, warn=False)
    return draw_sample(ds, list(range(len(ds))), seed=0)


def interval(x: np.ndarray, seed: int = 0) -> tuple[float, float, float]:
    idx = np.random.default_rng(seed).integers(0, len(x), size=(2000, len(x)))
    lo, hi = np.percentile(x[idx].mean(axis=1), [2.5, 97.5])
    return float(x.mean()), float(lo), float(hi)


def quality(pipe, motion) -> None:
    from ikmo import kinematics
    from ikmo.eval.margins import MARGINS_FILE
    from ikmo.long import OVERLAP_FRAMES

    joints = motion.joints
    speed, jerk = speed_and_jerk(joints)
    seams = [a + OVERLAP_FRAMES for a, _ in motion.meta["windows"][1:]]
    rest = [c for c in range(HALF, len(jerk) - HALF, 2 * HALF) if min(abs(c - s) for s in seams) > 2 * HALF]
    print(f"seams at frames {seams}; ratios to the median of {len(rest)} windows elsewhere:")
    for name, x in (("speed", speed), ("jerk", jerk)):
        ratio = window_means(x, seams) / np.median(window_means(x, rest))
        out, n = outside_band(x, rest)
        print(f"  {name:5s} at the seams {np.round(ratio, 2).tolist()}; windows elsewhere outside {BAND[0]}–{BAND[1]}×: {out}/{n} "
              f"({100 * out / n:.0f} %)")
    clips = real_test_clips(pipe)
    for name, k in (("speed", 0), ("jerk", 1)):
        out = total = 0
        for i, n in enumerate(clips.lengths):
            if n < 8 * HALF:
                continue
            x = speed_and_jerk(clips.joints[i, :n])[k]
            o, t = outside_band(x, list(range(HALF, len(x) - HALF, 2 * HALF)))
            out, total = out + o, total + t
        print(f"  real test clips ({len(clips.lengths)}): {name} windows outside {BAND[0]}–{BAND[1]}× their clip's median: "
              f"{out}/{total} ({100 * out / max(total, 1):.0f} %)")
    pieces = [joints[a : a + 196] for a in range(0, len(joints) - 195, 196)]
    ours = np.array([float(kinematics.skating_ratio(p[None], np.array([len(p)]), skeleton=pipe.skeleton)[0]) for p in pieces])
    walking = [i for i, c in enumerate(clips.captions) if "walk" in c.lower()]
    real = np.asarray(kinematics.skating_ratio(clips.joints[walking], np.asarray(clips.lengths)[walking], skeleton=pipe.skeleton),
                      dtype=np.float64).reshape(-1)
    margin = json.loads(MARGINS_FILE.read_text())["metrics"]["skating_ratio"]["margin"]
    (om, olo, ohi), (rm, rlo, rhi) = interval(ours), interval(real)
    diff = om - rm
    verdict = "worse beyond the margin" if olo - rhi > margin else "no worse than real beyond the margin"
    print(f"foot skating: 60 s motion {om:.4f} [{olo:.4f}, {ohi:.4f}] ({len(pieces)} pieces of 196 frames); real walking test "
          f"clips {rm:.4f} [{rlo:.4f}, {rhi:.4f}] ({len(walking)} clips); difference {diff:+.4f}, margin {margin:.4f}: {verdict}")


if __name__ == "__main__":
    main()
