"""A small stand-in SMPL model file (SMPL itself is licensed per user): the SMPL layout (24
joints, the 6890-vertex topology smplx expects) whose rest joints are a HumanML3D T-pose and
whose vertices sit on the joints, so smplx's blend skinning moves the joints as a plain
rotation chain does; and that chain, written independently with scipy."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ikmo.agents.poses import library_pose
from ikmo.skeleton import HUMANML3D

PARENTS = [*HUMANML3D.parents, 20, 21]  # SMPL's 24: hands hang off the wrists


def write_fake_smpl(path: Path) -> np.ndarray:
    """Write the model to ``path`` (``.npz``); returns its rest joints ``[24, 3]``."""
    rest = np.zeros((24, 3))
    rest[:22] = library_pose("t-pose")
    rest[22] = rest[20] + [0.08, 0, 0]
    rest[23] = rest[21] - [0.08, 0, 0]
    V = 6890
    v = np.zeros((V, 3))
    v[:24] = rest
    weights = np.zeros((V, 24))
    weights[np.arange(24), np.arange(24)] = 1
    weights[24:, 0] = 1
    reg = np.zeros((24, V))
    reg[np.arange(24), np.arange(24)] = 1
    np.savez(
        path, v_template=v, shapedirs=np.zeros((V, 3, 10)), posedirs=np.zeros((V, 3, 207)), J_regressor=reg,
        weights=weights, kintree_table=np.array([[4294967295, *PARENTS[1:]], list(range(24))]), f=np.array([[0, 1, 2]]),
    )  # fmt: skip
    return rest


def smpl_fk(rest: np.ndarray, global_orient: np.ndarray, body_pose: np.ndarray) -> np.ndarray:
    """``[24, 3]`` joints of the rotation chain (axis-angle ``global_orient [3]``, ``body_pose [69]``)."""
    rots = [Rotation.from_rotvec(global_orient)] + [Rotation.from_rotvec(r) for r in np.asarray(body_pose).reshape(23, 3)]
    world = [rots[0]]
    out = np.zeros((24, 3))
    out[0] = rest[0]
    for j in range(1, 24):
        p = PARENTS[j]
        world.append(world[p] * rots[j])
        out[j] = out[p] + world[p].apply(rest[j] - rest[p])
    return out
