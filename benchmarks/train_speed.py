"""Training throughput, side by side in one run: real (unpadded) training frames per second of
the ControlNet recipe as it was shipped (``bf16: true``, one DataLoader worker) against the
recipe now (``bf16: auto``: bfloat16 only where it is native; no worker process competing for
two cores), same data, same base, same batches, and the loss of each step.

    python -m benchmarks.train_speed [--steps 12] [--batch-size 32] [--threads 2] [--noise-seed 1 --window 50]

Frames per second count the frames the step trained on (a cropped clip counts its crop), over
the steps after the first two (start-up). Batches depend only on (seed, step), not on the
worker count, so the loss curves of two fp32 variants are identical step for step; a bfloat16
variant differs by its rounding, printed as the largest relative loss difference.

``--noise-seed N`` adds the recipe now with another seed (other batches, noise and controls):
the loss curves are then also compared as means over windows of ``--window`` steps, the
shipped recipe's difference from the recipe now beside the difference another seed makes (the
noise floor a curve is "equal within").
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import os
import statistics
import tempfile
from pathlib import Path

from rich.console import Console
from rich.table import Table

from ikmo.paths import assets_dir, cache_dir
from ikmo.train import load_train_config, train
from ikmo.train.loop import bf16_wanted, cpu_has_bf16

RECIPE = Path(__file__).resolve().parents[1] / "configs" / "default" / "control_dual.yaml"
VARIANTS = {
    "shipped (bf16 on, 1 worker)": {"bf16": True, "num_workers": 1},
    "now (bf16 auto, no worker)": {"bf16": "auto", "num_workers": 0},
}


def run(name: str, flags: dict, args: argparse.Namespace, root: Path) -> list[dict[str, str]]:
    out = root / name.split()[0] / str(flags.get("seed", 0))
    cfg = load_train_config(
        RECIPE, base=str(assets_dir() / "default"), data=args.data, out=str(out), steps=args.steps, batch_size=args.batch_size,
        log_every=1, save_every=10**9, threads=args.threads, lr_schedule="constant", **flags,
    )  # fmt: skip
    train(cfg, progress=True)
    with open(out / "log.csv") as f:
        return list(csv.DictReader(f))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=12)
    ap.add_argument("--batch-size", type=int, default=32, help="the recipe's")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--data", default=str(cache_dir() / "data" / "open+bandai2"))
    ap.add_argument("--noise-seed", type=int, default=None, help="add the recipe now with this seed: the noise floor")
    ap.add_argument("--window", type=int, default=50, help="steps per window of the windowed loss comparison")
    ap.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = ap.parse_args()
    os.environ.setdefault("IKMO_CACHE", str(cache_dir()))
    import torch

    console = Console()
    console.print(f"CPU: {torch.backends.cpu.get_cpu_capability()}, native bfloat16: {cpu_has_bf16()}, "
                  f"bf16 'auto' here: {bf16_wanted('auto', torch.device('cpu'))}; {args.threads} threads")  # fmt: skip
    variants = dict(VARIANTS)
    if args.noise_seed is not None:
        variants[f"now, seed {args.noise_seed} (noise floor)"] = {**VARIANTS["now (bf16 auto, no worker)"], "seed": args.noise_seed}
    with tempfile.TemporaryDirectory() as tmp:
        logs = {name: run(name, flags, args, Path(tmp)) for name, flags in variants.items()}
    table = Table(title=f"ControlNet training, batch {args.batch_size}, {args.steps} steps each (frames/s over steps 3-{args.steps})")
    for col in ("variant", "frames/s (median)", "s/step (median)", "speed-up", "loss, step 1", f"loss, step {args.steps}"):
        table.add_column(col, justify="right")
    results = {}
    for name, rows in logs.items():
        timed = rows[2:]
        seconds = [float(b["seconds"]) - float(a["seconds"]) for a, b in itertools.pairwise(rows[1:])]
        results[name] = {
            "frames_per_s": statistics.median(float(r["frames_per_s"]) for r in timed),
            "seconds_per_step": statistics.median(seconds),
            "losses": [float(r["loss"]) for r in rows],
        }
    first = next(iter(results.values()))
    for name, r in results.items():
        table.add_row(name, f"{r['frames_per_s']:.0f}", f"{r['seconds_per_step']:.2f}", f"{r['frames_per_s'] / first['frames_per_s']:.1f}x",
                      f"{r['losses'][0]:.5f}", f"{r['losses'][-1]:.5f}")  # fmt: skip
    console.print(table)
    curves = [r["losses"] for r in results.values()]
    a, b = curves[0], curves[1]
    worst = max(abs(x - y) / max(abs(y), 1e-12) for x, y in zip(a, b, strict=True))
    console.print(f"largest relative loss difference over the {args.steps} steps: {worst:.2e}")
    if len(curves) > 2:
        windowed = window_comparison(a, b, curves[2], args.window)
        results["windows"] = windowed
        shipped = max(abs(w["shipped_minus_now"]) for w in windowed)
        floor = max(abs(w["seed_minus_now"]) for w in windowed)
        console.print(windows_table(windowed, args.noise_seed))
        console.print(f"largest windowed difference: shipped − now {shipped:.5f}, another seed − now {floor:.5f} "
                      f"({'within' if shipped <= floor else 'beyond'} the seed-to-seed noise)")  # fmt: skip
    if args.json:
        args.json.write_text(json.dumps({"args": {k: str(v) for k, v in vars(args).items()}, "results": results}, indent=2))


def window_comparison(shipped: list[float], now: list[float], other_seed: list[float], window: int) -> list[dict[str, float]]:
    """Mean loss over each window of steps for the three curves, and the two differences from ``now``."""
    out = []
    for start in range(0, len(now), window):
        part = slice(start, start + window)
        m = [statistics.fmean(c[part]) for c in (shipped, now, other_seed)]
        out.append({"first_step": start + 1, "last_step": min(start + window, len(now)), "shipped": m[0], "now": m[1],
                    "other_seed": m[2], "shipped_minus_now": m[0] - m[1], "seed_minus_now": m[2] - m[1]})  # fmt: skip
    return out


def windows_table(windows: list[dict[str, float]], seed: int) -> Table:
    table = Table(title="mean training loss per window of steps")
    for col in ("steps", "shipped", "now", f"now, seed {seed}", "shipped − now", "seed − now"):
        table.add_column(col, justify="right")
    for w in windows:
        table.add_row(f"{w['first_step']}-{w['last_step']}", *(f"{w[k]:.5f}" for k in ("shipped", "now", "other_seed")),
                      f"{w['shipped_minus_now']:+.5f}", f"{w['seed_minus_now']:+.5f}")  # fmt: skip
    return table


if __name__ == "__main__":
    main()
