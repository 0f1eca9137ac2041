"""Feet through the floor in what users receive, with and without the foot clean-up's last step
(``FinishOptions.floor``, ``ikmo.postprocess.keep_feet_above_floor``: any foot left under the
floor lifted out by bending its knee), on the README's request: a 2 m circle, arms raised at
frame 60, a right kick at frame 140, the shipped model, seeds 0..n-1.

Each seed is sampled once; its sampler output is finished twice, the floor step off (finishing
as it was before 2026-12-25) and on, so the two differ by that step alone. Per seed: the frames with an
ankle or toe over 1 cm under the floor (``ikmo.eval.realism.feet_below_floor``), the deepest
foot joint, the foot skating ratio and the planted feet's float. The picture draws each seed's lowest foot joint over
time, both ways. The evaluation's paired numbers are in docs/benchmarks.md.

    python -m benchmarks.feet_floor [--seeds 8] [--png docs/figures/feet_floor.png] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from ikmo import kinematics
from ikmo.eval import realism
from ikmo.finish import FinishOptions, finish_motion
from ikmo.generate import build_spec
from ikmo.pipeline import GenerationOptions, IKMoPipeline
from ikmo.utils.atomic import atomic_path, write_text_atomic

README_REQUEST = {"trajectory": "circle:radius=2", "keyframes": ["pose:arms-up@60", "pose:kick-right@140"]}


def finished_both_ways(seeds: int) -> dict[str, np.ndarray]:
    """``{"off": [S, T, J, 3], "on": [S, T, J, 3], "keyframes": [T]}`` for seeds 0..seeds-1."""
    pipe = IKMoPipeline.from_pretrained()
    spec = build_spec("a person walks in a circle", **README_REQUEST)
    controls = spec.to_controls().repeat(seeds)
    gen = pipe.generate([spec.prompt] * seeds, [spec.length] * seeds, controls, GenerationOptions(seed=0, progress=False))
    arrays = {k: getattr(controls, k).numpy() for k in ("traj", "traj_mask", "poses", "pose_mask", "joint_mask")}
    out: dict[str, list[np.ndarray]] = {"off": [], "on": []}
    for i in range(seeds):
        row = {k: a[i] for k, a in arrays.items()}
        for name, floor in (("off", False), ("on", True)):
            _, joints = finish_motion(gen.raw_features[i], pipe.skeleton, **row, options=FinishOptions(floor=floor))
            out[name].append(joints)
        np.testing.assert_array_equal(out["on"][-1], gen.joints[i])  # "on" is what users receive
    return {"off": np.stack(out["off"]), "on": np.stack(out["on"]), "keyframes": arrays["pose_mask"][0]}


def per_seed(joints: np.ndarray, skeleton) -> dict[str, list[float]]:
    feet = list(skeleton.feet_left) + list(skeleton.feet_right)
    return {
        "feet_below_floor": [realism.feet_below_floor(m, skeleton) for m in joints],
        "deepest_m": [float(m[:, feet, 1].min()) for m in joints],
        "skating_ratio": np.asarray(kinematics.skating_ratio(joints, skeleton=skeleton), np.float64).tolist(),
        "foot_float_m": [realism.foot_contact_height(m, skeleton).floating for m in joints],
    }


def draw(runs: dict[str, np.ndarray], skeleton, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    feet = list(skeleton.feet_left) + list(skeleton.feet_right)
    fig, axes = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True, sharey=True)
    for ax, (name, title) in zip(axes, (("off", "before: no floor step"), ("on", "now: what users receive")), strict=True):
        for m in runs[name]:
            ax.plot(m[:, feet, 1].min(axis=1) * 100, lw=0.9, alpha=0.8)
        ax.axhline(0, color="k", lw=0.8)
        ax.axhspan(-100 * realism.FLOOR_DEPTH_M, -8, color="tab:red", alpha=0.08)
        for t in np.flatnonzero(runs["keyframes"]):
            ax.axvline(t, color="grey", ls=":", lw=0.8)
        ax.set_ylim(-7, 12)
        ax.set_ylabel("lowest foot joint (cm)")
        ax.set_title(title, fontsize=10)
    axes[-1].set_xlabel("frame (20 fps); dotted: keyframes; shaded: over 1 cm under the floor")
    fig.suptitle(f"README request, shipped model, {len(runs['on'])} seeds", fontsize=11)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--png", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    from ikmo.skeleton import HUMANML3D

    runs = finished_both_ways(args.seeds)
    table = {name: per_seed(runs[name], HUMANML3D) for name in ("off", "on")}
    print(f"{'':22s} {'floor step off':>16s} {'on (shipped)':>16s}")
    for key, scale, unit in (("feet_below_floor", 100, "% of frames"), ("deepest_m", 100, "cm"), ("skating_ratio", 1, ""),
                              ("foot_float_m", 100, "cm")):
        off, on = (np.asarray(table[n][key]) * scale for n in ("off", "on"))
        print(f"{key + (f' ({unit})' if unit else ''):22s} {off.mean():16.3f} {on.mean():16.3f}   per seed off {np.round(off, 2).tolist()}")
        print(f"{'':22s} {'':16s} {'':16s}   per seed on  {np.round(on, 2).tolist()}")
    if args.png is not None:
        draw(runs, HUMANML3D, args.png)
        print(f"wrote {args.png}")
    if args.json is not None:
        write_text_atomic(args.json, json.dumps({"seeds": args.seeds, **table}, indent=1) + "\n")


if __name__ == "__main__":
    main()
