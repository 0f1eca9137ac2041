"""Rust kinematics vs the torch twin vs numpy, measured side by side in one run.

    python benchmarks/kin.py [--threads 2] [--repeat 7]

Prints one table of median wall times and ratios. Every contender gets the same thread count.
"""

from __future__ import annotations

import argparse
import os

import numpy as np
import torch
from rich.console import Console
from rich.table import Table

from benchmarks.numpy_reference import control_rows, skating_ratio
from benchmarks.timing import median_time
from ikmo import _kin, kin, kinematics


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
    t_rust = median_time(lambda: kin.recover_joints(feats), args.repeat)
    with torch.no_grad():
        t_twin = median_time(lambda: kinematics.recover_from_ric(feats_t), args.repeat)
    t_copy = median_time(lambda: (feats.copy(), joints_like.copy()), args.repeat)

    # Metrics, B=256.
    joints = kin.recover_joints(feats)
    hint = joints + rng.normal(0, 0.2, joints.shape).astype(np.float32)
    mask = rng.random(joints.shape[:3]) < 0.1
    mask[:, 0, 0] = True
    t_metrics_rust = median_time(lambda: (kin.skating_ratio(joints), kin.control_errors(joints, hint, mask)), args.repeat)
    t_metrics_np = median_time(lambda: (skating_ratio(joints), control_rows(joints, hint, mask)), args.repeat)
    assert np.allclose(kin.skating_ratio(joints), skating_ratio(joints))
    assert np.allclose(kin.control_errors(joints, hint, mask), control_rows(joints, hint, mask), atol=1e-5)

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
    t_guid_rust = median_time(lambda: kin.guidance_loss_grad(z, mean, std, traj, tm, pose, pm), args.repeat)
    t_guid_twin = median_time(lambda: kinematics.guidance_grad_torch(*torch_args), args.repeat)

    table = Table(title=f"ikmo-kin benchmark ({args.threads} threads; rayon {_kin.num_threads()}; median of {args.repeat})")
    for col in ("kernel", "ikmo-kin (Rust)", "baseline", "baseline time", "speed-up", "target"):
        table.add_column(col)
    ms = lambda s: f"{s * 1e3:.2f} ms"  # noqa: E731
    table.add_row("features→joints B=256 T=196", ms(t_rust), "torch twin", ms(t_twin), f"{t_twin / t_rust:.1f}x", "≥ 4x")
    table.add_row("", "", "numpy copy of in+out", ms(t_copy), f"{t_copy / t_rust:.1f}x", "≥ 1x")
    table.add_row("skating + control B=256", ms(t_metrics_rust), "numpy loops", ms(t_metrics_np), f"{t_metrics_np / t_metrics_rust:.1f}x", "≥ 20x")
    table.add_row("guidance loss+grad B=32 T=196", ms(t_guid_rust), "torch autograd (twin)", ms(t_guid_twin), f"{t_guid_twin / t_guid_rust:.1f}x", "≥ 10x")
    Console().print(table)


if __name__ == "__main__":
    main()
