"""Does the respaced sampler keep the control accuracy of the full chain? The shipped model's
full method on the same real held-out motions and control signals, sampled with 100 respaced
steps and with all 1000, side by side in one run; prints Avg.err, Pose Dist, Traj.err and the
100/1000 ratios (the model issue asks for 100 steps within 20 % of 1000).

    python -m benchmarks.sampler_steps [--motions 8] [--levels 1 25%] [--steps 100 1000]

Needs the prepared corpus (``ikmo data prepare``) and the shipped evaluator; uses the `quick`
evaluation protocol otherwise (its Motion Optimization settings, seeds and control sampling).
"""

from __future__ import annotations

import argparse
import time

from rich.console import Console
from rich.table import Table

KEYS = ("avg_err", "pose_dist", "traj_err_50", "loc_err_50", "skating_ratio")


def main() -> None:
    from ikmo.eval.protocol import PROTOCOLS, select_methods
    from ikmo.eval.runner import evaluate

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--motions", type=int, default=8, help="held-out motions per level")
    ap.add_argument("--levels", nargs="+", default=["1", "2", "5", "25%", "100%"])
    ap.add_argument("--steps", nargs=2, type=int, default=[100, 1000], metavar=("FEW", "FULL"))
    ap.add_argument("--model", default=None, help="checkpoint folder (default: the shipped model)")
    args = ap.parse_args()

    results: dict[int, dict[str, float]] = {}
    seconds: dict[int, float] = {}
    for steps in args.steps:
        proto = PROTOCOLS["quick"].with_overrides(motions=args.motions, levels=tuple(args.levels), steps=steps, mm_motions=0)
        start = time.perf_counter()
        res = evaluate(args.model, None, select_methods(["none"], False), proto, progress=True, log=lambda *_: None)
        seconds[steps] = time.perf_counter() - start
        row = next(r for r in res["rows"] if r["method"] == "ours" and r["level"] == "mean")["metrics"]
        results[steps] = {k: row[k]["mean"] for k in KEYS if k in row}

    few, full = args.steps
    table = Table(title=f"full method, {args.motions} held-out motions x levels {' '.join(args.levels)}")
    table.add_column("metric")
    table.add_column(f"{few} steps", justify="right")
    table.add_column(f"{full} steps", justify="right")
    table.add_column(f"{few}/{full}", justify="right")
    for k in KEYS:
        a, b = results[few].get(k), results[full].get(k)
        if a is None or b is None:
            continue
        table.add_row(k, f"{a:.4f}", f"{b:.4f}", f"{a / b:.2f}" if b else "-")
    table.add_row("seconds (whole run)", f"{seconds[few]:.0f}", f"{seconds[full]:.0f}", f"{seconds[few] / seconds[full]:.2f}")
    Console().print(table)


if __name__ == "__main__":
    main()
