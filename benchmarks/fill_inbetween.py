"""``ikmo edit --fill 10`` on real test motions against the interpolation row: what a user gets
when they keep every 10th frame of their clip and let the model fill the rest.

Each motion is a held-out test window (the evaluation's stratified draw, one per take, its
caption as the text), edited through :meth:`IKMoPipeline.edit` with ``fill=10`` (the kept
frames: 0, 10, 20, … and the last). Beside it, the evaluation's Interpolation baseline on the
same kept frames (pelvis path and pelvis-relative pose, each linearly interpolated). Both are
scored on the frames that were not kept: the in-between error, global and pelvis-relative
(``ikmo.eval.realism.inbetween_errors``). The difference is paired per motion; its 95 %
interval is a bootstrap over the motions, judged against the evaluation's margins file.

    python -m benchmarks.fill_inbetween [--motions 32] [--steps 100] [--json out.json] [--publish docs/results.md]
    python -m benchmarks.fill_inbetween --from-json out.json --publish docs/results.md   # without rerunning
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

import numpy as np

from ikmo.edit import fill_frames
from ikmo.eval import realism
from ikmo.eval.margins import MARGINS_FILE
from ikmo.motion_file import MotionFile
from ikmo.pipeline import GenerationOptions, IKMoPipeline

KEYS = ("inbetween_error", "inbetween_error_local")


def test_windows(pipe: IKMoPipeline, motions: int, seed: int):
    """The evaluation's stratified test windows (features de-normalised, captions, joints)."""
    from ikmo.data.dataset import MotionDataset
    from ikmo.eval.protocol import EvalProtocol
    from ikmo.eval.runner import default_data_for, draw_sample, seed_of, select_items
    from ikmo.eval.selection import item_infos
    from ikmo.pipeline import default_checkpoint_path

    data = default_data_for(pipe.ckpt.meta, default_checkpoint_path())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = MotionDataset(data, "test", seed=seed, warn=False)
    infos = item_infos(data, ds.ids, [ds.captions(i) for i in range(len(ds))])
    items = select_items(infos, EvalProtocol(motions=motions, seed=seed))
    return draw_sample(ds, items, seed_of(seed, "fill", "window"))


def scores(joints: np.ndarray, real: np.ndarray, kept: list[int], skeleton) -> dict[str, float]:
    controlled = np.zeros(len(real), bool)
    controlled[kept] = True
    ib = realism.inbetween_errors(joints[None], real[None], controlled[None], skeleton)
    return {"inbetween_error": float(ib.global_error), "inbetween_error_local": float(ib.pelvis_relative_error)}


def bootstrap(diff: np.ndarray, resamples: int = 2000, seed: int = 0) -> tuple[float, float]:
    idx = np.random.default_rng(seed).integers(0, len(diff), size=(resamples, len(diff)))
    lo, hi = np.percentile(diff[idx].mean(axis=1), [2.5, 97.5])
    return float(lo), float(hi)


LABELS = {"inbetween_error": "In-between error, global (m)", "inbetween_error_local": "In-between error, pelvis-relative (m)"}


def fill_section(report: dict) -> str:
    """The report's supplement: the fill row beside the interpolation row, with the paired interval."""
    from ikmo.eval.publish import section

    lines = [f"## In-betweening through `ikmo edit --fill {report['every']}`", "",
             f"What a user receives keeping every {report['every']}th frame of a clip: {report['motions']} held-out test "
             f"motions (stratified, one per take), {report['steps']} sampling steps, scored on the frames not kept; "
             f"the interpolation row on the same kept frames. Difference paired per motion, 95 % bootstrap interval, "
             f"judged against the margins file (`python -m benchmarks.fill_inbetween`, {report['seconds'] / 60:.0f} min).", "",
             "| Metric | `--fill` | Interpolation | Difference | 95 % interval | Margin | Verdict |", "|---|---:|---:|---:|:---:|---:|---|"]
    for k, m in report["metrics"].items():
        lines.append(f"| {LABELS.get(k, k)} | {m['fill']:.4f} | {m['interpolation']:.4f} | {m['difference']:+.4f} | "
                     f"[{m['lo']:+.4f}, {m['hi']:+.4f}] | {m['margin']:.4f} | {m['verdict']} |")
    return section("fill", "\n".join(lines))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--motions", type=int, default=32)
    ap.add_argument("--every", type=int, default=10)
    ap.add_argument("--steps", type=int, default=100, help="sampler steps (100: what `ikmo edit` uses)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None, help="also write the numbers here")
    ap.add_argument("--from-json", default=None, help="publish the numbers of an earlier run instead of running")
    ap.add_argument("--publish", default=None, help="put the result into this report (docs/results.md) as its fill section")
    args = ap.parse_args()
    if args.from_json:
        publish(json.loads(Path(args.from_json).read_text()), args.publish)
        return
    pipe = IKMoPipeline.from_pretrained()
    sample = test_windows(pipe, args.motions, args.seed)
    skel = pipe.skeleton
    rows: dict[str, dict[str, list[float]]] = {"fill": {k: [] for k in KEYS}, "interpolation": {k: [] for k in KEYS}}
    t0 = time.perf_counter()
    for i in range(sample.size):
        n = sample.lengths[i]
        real = sample.joints[i, :n]
        kept = fill_frames(n, args.every)
        motion = MotionFile(joints=real.astype(np.float32), text=sample.captions[i])
        out = pipe.edit(motion, fill=args.every, options=GenerationOptions(steps=args.steps, seed=args.seed + i, progress=False))
        mask = np.zeros(n, bool)
        mask[kept] = True
        interp = realism.interpolate_controls(real[None], mask[None], mask[None], skel)[0]
        for name, joints in (("fill", out.joints), ("interpolation", interp)):
            for k, v in scores(np.asarray(joints, np.float64), real, kept, skel).items():
                rows[name][k].append(v)
        print(f"\r{i + 1}/{sample.size} motions", end="", flush=True)
    print()
    margins = {k: v["margin"] for k, v in json.loads(MARGINS_FILE.read_text())["metrics"].items()}
    report = {"motions": sample.size, "every": args.every, "steps": args.steps, "seconds": round(time.perf_counter() - t0, 1),
              "ids": sample.ids, "metrics": {}}
    print(f"ikmo edit --fill {args.every} on {sample.size} held-out test motions ({args.steps} steps), "
          "frames not kept, metres; difference fill − interpolation, paired, 95 % bootstrap interval")
    for k in KEYS:
        a, b = np.array(rows["fill"][k]), np.array(rows["interpolation"][k])
        keep = np.isfinite(a) & np.isfinite(b)
        lo, hi = bootstrap(a[keep] - b[keep])
        verdict = ("fill better" if hi < -margins[k] else "interpolation better" if lo > margins[k]
                   else "fill ≤ interpolation (within noise)" if a[keep].mean() <= b[keep].mean() else "within noise")
        report["metrics"][k] = {"fill": float(a[keep].mean()), "interpolation": float(b[keep].mean()),
                                "difference": float((a[keep] - b[keep]).mean()), "lo": lo, "hi": hi, "margin": margins[k],
                                "verdict": verdict}
        print(f"  {k:24s} fill {a[keep].mean():.4f}  interpolation {b[keep].mean():.4f}  "
              f"Δ {(a[keep] - b[keep]).mean():+.4f} [{lo:+.4f}, {hi:+.4f}]  margin {margins[k]:.4f}: {verdict}")
    if args.json:
        from ikmo.utils.atomic import write_text_atomic

        write_text_atomic(args.json, json.dumps(report, indent=1))
    publish(report, args.publish)


def publish(report: dict, path: str | None) -> None:
    if path is None:
        return
    from ikmo.eval.publish import with_section
    from ikmo.utils.atomic import write_text_atomic

    write_text_atomic(path, with_section(Path(path).read_text(encoding="utf-8"), "fill", fill_section(report)))
    print(f"written {path}")


if __name__ == "__main__":
    main()
