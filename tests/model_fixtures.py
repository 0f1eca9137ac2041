"""A small synthetic HumanML3D- or KIT-layout dataset (no reference folder needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ikmo import kinematics
from ikmo.skeleton import get_skeleton
from tests.kin_fixtures import kit_offsets, random_motion

CAPTIONS = ["a person walks forward", "a person waves both hands", "someone runs in a circle", "a person turns left"]


def make_dataset(root: Path, n: int = 16, frames: int = 64, seed: int = 0, skeleton: str = "humanml3d") -> Path:
    """Write ``n`` motions with captions, Mean/Std and train/val/test splits under ``root``
    (``skeleton`` ``"kit"``: the KIT-ML layout, 251 dims in millimetres)."""
    rng = np.random.default_rng(seed)
    skel = get_skeleton(skeleton)
    offsets = kit_offsets() if skel.name == "kit" else None
    (root / "new_joint_vecs").mkdir(parents=True, exist_ok=True)
    (root / "texts").mkdir(parents=True, exist_ok=True)
    feats = []
    for i in range(n):
        joints = random_motion(rng, frames + 1, walk=2.0, skeleton=skel, offsets=offsets)
        f = kinematics.features_from_joints(joints, skeleton=skel, target_offsets=offsets)
        feats.append(f)
        np.save(root / "new_joint_vecs" / f"{i:06d}.npy", f)
        cap = CAPTIONS[i % len(CAPTIONS)]
        (root / "texts" / f"{i:06d}.txt").write_text(f"{cap}#{cap.replace(' ', '/OTHER ')}/OTHER#0.0#0.0\n")
    allf = np.concatenate(feats)
    np.save(root / "Mean.npy", allf.mean(0).astype(np.float32))
    np.save(root / "Std.npy", (allf.std(0) + 1e-2).astype(np.float32))
    ids = [f"{i:06d}" for i in range(n)]
    (root / "train.txt").write_text("\n".join(ids[: n - 4]) + "\n")
    (root / "val.txt").write_text("\n".join(ids[n - 4 : n - 2]) + "\n")
    (root / "test.txt").write_text("\n".join(ids[n - 2 :]) + "\n")
    (root / "all.txt").write_text("\n".join(ids) + "\n")
    return root
