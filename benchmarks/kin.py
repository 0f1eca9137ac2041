"""Rust kinematics vs the field's own formulation, the torch twin and numpy, side by side in one run.

    python benchmarks/kin.py [--threads 2] [--repeat 7]

Prints one table of median wall times and speed-ups. Every contender gets the same thread
count, and the contenders of each kernel run interleaved round by round (``side_by_side``), so
each speed-up is the median of ratios measured within the same rounds.
"""

from __future__ import annotations

import argparse
import os
import statistics

import numpy as np
import torch
from rich.console import Console
from rich.table import Table

from benchmarks import ric_reference
from benchmarks.numpy_reference import control_rows, skating_ratio
from benchmarks.timing import median_ratio, side_by_side
from ikmo import kinematics


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--threads", type=int, default=os.cpu_count() or 2)
    parser.add_argument("--repeat", type=int, default=21)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    os.environ["RAYON_NUM_THREADS"] = str(args.threads)
    rng = np.random.default_rng(0)

    # Features -> joints, B=256, T=196.
    feats = (rng.normal(0, 0.1, (256, 196, 263))).astype(np.float32)
    feats[..., 3] += 0.9
    feats_t = torch.from_numpy(feats)
    joints_like = np.empty((256, 196, 22, 3), np.float32)
    with torch.no_grad():
        recover = side_by_side(
            {
                "rust": lambda: kinematics.recover_joints(feats),
                "twin": lambda: kinematics.recover_from_ric(feats_t),
                "original": lambda: ric_reference.recover_from_ric(feats_t),
                "copy": lambda: (feats.copy(), joints_like.copy()),
            },
            args.repeat,
        )

    # Metrics, B=256.
    joints = kinematics.recover_joints(feats)
    hint = joints + rng.normal(0, 0.2, joints.shape).astype(np.float32)
    mask = rng.random(joints.shape[:3]) < 0.1
    mask[:, 0, 0] = True
    metrics = side_by_side(
        {
            "rust": lambda: (kinematics.skating_ratio(joints), kinematics.control_errors(joints, hint, mask)),
            "numpy": lambda: (skating_ratio(joints), control_rows(joints, hint, mask)),
        },
        args.repeat,
    )
    assert np.allclose(kinematics.skating_ratio(joints), skating_ratio(joints))
    assert np.allclose(kinematics.control_errors(joints, hint, mask), control_rows(joints, hint, mask), atol=1e-5)

    # Guidance loss + gradient, B=32, T=196.
    z = rng.normal(0, 1, (32, 196, 263)).astype(np.float32)
    mean = np.zeros(263, np.float32)
    mean[3] = 0.9
    std = np.full(263, 0.1, np.float32)
    traj = rng.normal(0, 1, (32, 196, 3)).astype(np.float32)
    pose = rng.normal(0, 0.5, (32, 196, 22, 3)).astype(np.float32)
    tm = rng.random((32, 196)) < 0.25
    pm = rng.random((32, 196)) < 0.25
    torch_args = [torch.from_numpy(a) for a in (z, mean, std, traj, tm, pose, pm)]
    guidance = side_by_side(
        {
            "rust": lambda: kinematics.guidance_loss_grad(z, mean, std, traj, tm, pose, pm),
            "twin": lambda: kinematics.guidance_grad_torch(*torch_args),
        },
        args.repeat,
    )

    table = Table(title=f"ikmo-kin benchmark ({args.threads} threads; rayon {kinematics.num_threads()}; {args.repeat} interleaved rounds of ≥ 0.1 s blocks, medians)")
    for col in ("kernel", "ikmo-kin (Rust)", "baseline", "baseline time", "speed-up", "target"):
        table.add_column(col)

    def row(kernel: str, times: dict[str, list[float]], baseline: str, label: str, target: str) -> None:
        ms = lambda s: f"{statistics.median(s) * 1e3:.2f} ms"  # noqa: E731
        speedup = median_ratio(times[baseline], times["rust"])
        table.add_row(kernel, ms(times["rust"]) if kernel else "", label, ms(times[baseline]), f"{speedup:.1f}x", target)

    row("features→joints B=256 T=196", recover, "original", "HumanML3D's formulation (torch)", "≥ 4x")
    row("", recover, "twin", "torch twin", "≥ 4x")
    row("", recover, "copy", "numpy copy of in+out", "≥ 1x")
    row("skating + control B=256", metrics, "numpy", "numpy loops", "≥ 20x")
    row("guidance loss+grad B=32 T=196", guidance, "twin", "torch autograd (twin)", "≥ 10x")
    Console().print(table)


if __name__ == "__main__":
    main()
