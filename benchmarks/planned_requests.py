"""Planned requests: what users write (a path from the planner's grammar, poses from the
library), not controls taken from a test motion. The default evaluation's keyframes come from
the walking clips themselves, so it never asks for a pose the walk does not already hold; here
every path is walked with no keyframe, with one library pose, and with the README's two.

Per request, over seeds 0..n-1 of the shipped model (finished motion; the sampler output in
brackets where it differs in kind): the foot skating ratio (real test motions 0.072), the share
of frames whose lowest foot joint hovers over 3 cm above the floor, feet below the floor, the
pelvis's mean distance from its path and the keyframes' mean joint error (both after finishing).

    python -m benchmarks.planned_requests [--seeds 6] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from ikmo import kinematics
from ikmo.eval import realism
from ikmo.generate import build_spec
from ikmo.pipeline import GenerationOptions, IKMoPipeline
from ikmo.utils.atomic import write_text_atomic

PATHS = {"circle:radius=2": "a person walks in a circle", "line:length=4": "a person walks forward",
         "s_curve:length=4": "a person walks along a curve"}
KEYFRAMES = {"none": [], "arms-up@60": ["pose:arms-up@60"], "kick-right@140": ["pose:kick-right@140"],
             "README's two": ["pose:arms-up@60", "pose:kick-right@140"]}
#: The lowest foot joint this high (m) above the floor is hovering, not standing.
HOVER_M = 0.03


def measure(pipe: IKMoPipeline, text: str, path: str, keyframes: list[str], seeds: int) -> dict[str, float]:
    spec = build_spec(text, trajectory=path, keyframes=keyframes)
    controls = spec.to_controls()
    gen = pipe.generate([spec.prompt] * seeds, [spec.length] * seeds, controls.repeat(seeds), GenerationOptions(seed=0, progress=False))
    sk = pipe.skeleton
    feet = list(sk.feet_left) + list(sk.feet_right)
    traj, traj_mask = controls.traj[0].numpy(), controls.traj_mask[0].numpy()
    keys = controls.pose_mask[0].numpy()
    placed = [kinematics.align_pose(j, controls.poses[0].numpy(), keys, traj, traj_mask) for j in gen.joints]
    key_err = [float(np.linalg.norm(j[keys] - p[keys], axis=-1).mean()) for j, p in zip(gen.joints, placed, strict=True)] if keys.any() else [0.0]
    return {
        "frames": spec.length,
        "pelvis_speed_m_s": float(np.linalg.norm(np.diff(traj[traj_mask][:, [0, 2]], axis=0), axis=-1).mean() * sk.fps),
        "skating": float(np.mean(kinematics.skating_ratio(gen.joints, skeleton=sk))),
        "skating_sampler": float(np.mean(kinematics.skating_ratio(gen.raw_joints, skeleton=sk))),
        "hover": float((gen.joints[:, :, feet, 1].min(axis=2) > HOVER_M).mean()),
        "feet_below_floor": float(np.mean([realism.feet_below_floor(j, sk) for j in gen.joints])),
        "pelvis_err_m": float(np.linalg.norm(gen.joints[:, traj_mask, 0] - traj[traj_mask], axis=-1).mean()),
        "keyframe_err_m": float(np.mean(key_err)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    pipe = IKMoPipeline.from_pretrained()
    start = time.time()
    rows = []
    print(f"{'path':18s} {'keyframes':16s} {'m/s':>5s} {'skating (sampler)':>18s} {'hover':>6s} {'below':>6s} {'pelvis mm':>9s} {'key mm':>7s}")
    for path, text in PATHS.items():
        for name, keys in KEYFRAMES.items():
            r = {"path": path, "keyframes": name, **measure(pipe, text, path, keys, args.seeds)}
            rows.append(r)
            print(f"{path:18s} {name:16s} {r['pelvis_speed_m_s']:5.2f} {r['skating']:8.2f} ({r['skating_sampler']:.2f})    "
                  f"{r['hover']:6.2f} {r['feet_below_floor']:6.3f} {r['pelvis_err_m'] * 1000:9.2f} {r['keyframe_err_m'] * 1000:7.2f}")
    print(f"{args.seeds} seeds a request, {time.time() - start:.0f} s")
    if args.json is not None:
        write_text_atomic(args.json, json.dumps({"seeds": args.seeds, "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
