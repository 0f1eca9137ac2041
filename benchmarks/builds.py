"""Two checkouts of ikmo timed side by side, interleaved: is a change slower?

    python -m benchmarks.builds OLD_CHECKOUT [NEW_CHECKOUT (default: this one)] [--rounds 3]

Each checkout needs its built extension in ``python/ikmo`` (``pip install -e .`` builds it in
place; for another checkout, ``maturin build --release`` and unpack the wheel's ``_kin`` there).
Every round runs the same measurements of both checkouts, each in a fresh interpreter with that
checkout first on the path, alternating which goes first, so load on the machine hits both
alike. The measurements are the kinematics kernels of ``benchmarks.kin`` at B=256, T=196
(features → joints, joints → features, one guidance gradient, 500 fused descent iterations on
B=32) and one controlled 196-frame generation of ``benchmarks.generate`` at 100 steps. The
table gives each checkout's median over rounds and the ratio new / old.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

from rich.console import Console
from rich.table import Table

PROBE = textwrap.dedent(
    r"""
    import json, time, warnings
    warnings.simplefilter("ignore")
    import numpy as np, torch
    torch.set_num_threads(2)
    from ikmo import _kin
    from ikmo.pipeline import GenerationOptions, IKMoPipeline
    from benchmarks.generate import controls

    def best(fn, repeat=5):
        times = []
        for _ in range(repeat):
            t = time.perf_counter(); fn(); times.append(time.perf_counter() - t)
        return min(times)

    rng = np.random.default_rng(0)
    pipe = IKMoPipeline.from_pretrained()
    mean, std = pipe.mean.numpy().astype(np.float32), pipe.std.numpy().astype(np.float32)
    z = rng.standard_normal((256, 196, 263)).astype(np.float32) * 0.1
    feats = z * std + mean
    joints = _kin.recover_joints(feats, "humanml3d")
    c = controls()
    arrays = [np.ascontiguousarray(x.repeat(256, *[1] * (x.ndim - 1)).numpy()) for x in (c.traj, c.traj_mask, c.poses, c.pose_mask)]
    small = [a[:32] for a in arrays]
    out = {
        "features -> joints": best(lambda: _kin.recover_joints(feats, "humanml3d")),
        "joints -> features": best(lambda: _kin.features_from_joints(joints, "humanml3d", None, None), 3),
        "guidance gradient": best(lambda: _kin.guidance_loss_grad(z, mean, std, *arrays, "humanml3d")),
        "descent, 500 iterations": best(lambda: _kin.guidance_descend(
            z[:32].copy(), mean, std, *small, "humanml3d", np.full(32, 0.5, np.float32), None, 500, True, 3.0), 3),
    }
    opts = GenerationOptions(progress=False, seed=0)
    pipe.generate(["a person walks"], [196], c, GenerationOptions(progress=False, steps=2))  # warm up
    t = time.perf_counter()
    pipe.generate(["a person walks along a winding path and strikes poses"], [196], c, opts)
    out["generation, 100 steps"] = time.perf_counter() - t
    print(json.dumps(out))
    """
)


def measure(checkout: Path) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": f"{checkout / 'python'}{os.pathsep}{checkout}"}
    proc = subprocess.run([sys.executable, "-c", PROBE], cwd=checkout, env=env, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise SystemExit(f"{checkout}: the probe failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("old", type=Path)
    parser.add_argument("new", type=Path, nargs="?", default=Path(__file__).resolve().parents[1])
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    runs: dict[str, list[dict[str, float]]] = {"old": [], "new": []}
    console = Console()
    for r in range(args.rounds):
        order = ("old", "new") if r % 2 == 0 else ("new", "old")
        for name in order:
            runs[name].append(measure(getattr(args, name).resolve()))
            console.print(f"round {r + 1}/{args.rounds}: {name} done")
    table = Table(title=f"{args.old} (old) vs {args.new} (new), median of {args.rounds} interleaved rounds, seconds")
    for col in ("measurement", "old", "new", "new / old"):
        table.add_column(col, justify="left" if col == "measurement" else "right")
    for key in runs["old"][0]:
        old = sorted(run[key] for run in runs["old"])[args.rounds // 2]
        new = sorted(run[key] for run in runs["new"])[args.rounds // 2]
        table.add_row(key, f"{old:.4f}", f"{new:.4f}", f"{new / old:.2f}")
    console.print(table)


if __name__ == "__main__":
    main()
