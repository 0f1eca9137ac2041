"""Seconds per 196-frame controlled motion on this machine, measured side by side in one run:
1000 and 100 sampler steps, Motion Optimization with the Rust gradient and with the torch twin.

    python -m benchmarks.generate [--model CKPT] [--threads 2] [--skip-1000-torch]

The controls are a 4 m S-curve trajectory on every 4th frame and keyframe poses at five frames
taken from a real motion when the shared reference folder is there (a standing pose otherwise).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from rich.console import Console
from rich.table import Table

from ikmo.agents.poses import library_pose
from ikmo.agents.trajectory import parse_inline
from ikmo.control import Controls
from ikmo.diffusion import GuidanceConfig
from ikmo.pipeline import GenerationOptions, IKMoPipeline

FRAMES = 196


def controls() -> Controls:
    path = parse_inline("s-curve:length=4", frames=FRAMES)
    traj_mask = np.zeros(FRAMES, bool)
    traj_mask[::4] = True
    poses = np.zeros((FRAMES, 22, 3), np.float32)
    pose_mask = np.zeros(FRAMES, bool)
    for frame, name in zip((20, 60, 100, 140, 180), ("t-pose", "arms-up", "squat", "kick-right", "t-pose"), strict=True):
        poses[frame] = library_pose(name)
        pose_mask[frame] = True
    return Controls.from_numpy(path.points * traj_mask[:, None], traj_mask, poses, pose_mask)


def seconds(pipe: IKMoPipeline, steps: int, backend: str, c: Controls) -> tuple[float, float]:
    opts = GenerationOptions(steps=steps, optimization=GuidanceConfig(backend=backend), progress=False, seed=0)
    start = time.perf_counter()
    gen = pipe.generate(["a person walks along a winding path and strikes poses"], [FRAMES], c, opts)
    elapsed = time.perf_counter() - start
    err = np.linalg.norm(gen.joints[0, c.traj_mask[0].numpy(), 0] - c.traj[0, c.traj_mask[0]].numpy(), axis=-1).mean()
    return elapsed, float(err)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--model", default=None, help="checkpoint folder (default: the shipped model)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--skip-1000-torch", action="store_true", help="skip the slowest cell (1000 steps, torch twin)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    pipe = IKMoPipeline.from_pretrained(args.model)
    c = controls()
    table = Table(title=f"seconds per {FRAMES}-frame controlled motion ({args.threads} threads)")
    for col in ("sampler steps", "guidance gradient", "seconds", "Traj. mean error (m)"):
        table.add_column(col)
    results = {}
    for steps in (100, 1000):
        for backend in ("rust", "torch"):
            if steps == 1000 and backend == "torch" and args.skip_1000_torch:
                continue
            secs, err = seconds(pipe, steps, backend, c)
            results[(steps, backend)] = secs
            table.add_row(str(steps), "Rust (ikmo-kin)" if backend == "rust" else "torch twin (autograd)", f"{secs:.1f}", f"{err:.4f}")
    console = Console()
    console.print(table)
    for steps in (100, 1000):
        if (steps, "torch") in results:
            console.print(f"{steps} steps: Rust guidance {results[(steps, 'torch')] / results[(steps, 'rust')]:.1f}x faster end to end")
    console.print(f"1000 vs 100 steps (Rust): {results[(1000, 'rust')] / results[(100, 'rust')]:.1f}x")


if __name__ == "__main__":
    main()
