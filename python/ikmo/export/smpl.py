"""SMPL / AMASS-style parameters of a motion: ``poses [T, 72]`` (axis-angle, SMPL's 24 joints),
``trans [T, 3]``, ``betas``, ``mocap_framerate``, for pipelines that take SMPL bodies.

The rotations are fitted against *the user's* SMPL model's rest joints (its template, β = 0;
SMPL is licensed per user, so ikmo ships none): each joint's local rotation turns the template's
bone onto the motion's, so SMPL's own forward kinematics with these parameters reproduces the
motion's bone directions, and its joints wherever the model's bone lengths equal the motion's.
SMPL's frame is Y up like HumanML3D's (AMASS files add a Z-up root turn; ``up="z"`` writes
that). The hands (joints 22, 23) are not in HumanML3D and stay at rest.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from ikmo.errors import ShapeError
from ikmo.export.common import fit_motion
from ikmo.export.rig import RigSkeleton, fit_rig
from ikmo.export.rigs import Y_TO_Z_UP
from ikmo.skeleton import HUMANML3D
from ikmo.utils.atomic import atomic_path

SMPL_JOINTS = 24


def smpl_rest_joints(model: str | Path | None = None, gender: str = "neutral") -> np.ndarray:
    """``[24, 3]`` rest joints of the SMPL model file (``J_regressor @ v_template``)."""
    from ikmo.agents.estimators import SmplPoseEstimator

    est = SmplPoseEstimator(model, gender=gender, camera_frame=False)
    est._load()  # checks the file: no pickles, every SMPL array there
    with np.load(est.model_path, allow_pickle=False) as z:
        reg, template = np.asarray(z["J_regressor"], np.float64), np.asarray(z["v_template"], np.float64)
    if reg.shape[0] != SMPL_JOINTS:
        raise ShapeError(f"{est.model_path}: J_regressor has {reg.shape[0]} joints, SMPL has {SMPL_JOINTS}")
    return reg @ template


def smpl_parameters(source: Any, *, model: str | Path | None = None, gender: str = "neutral", up: str = "y") -> dict[str, np.ndarray]:
    """The SMPL parameters of a HumanML3D motion (a ``MotionFile`` or joints ``[T, 22, 3]``)."""
    if up not in ("y", "z"):
        raise ShapeError(f"up: expected 'y' (SMPL's own frame) or 'z' (AMASS), got {up!r}")
    base = fit_motion(source)  # checks the input and converts it to metres
    if base.skeleton.name != "humanml3d":
        raise ShapeError(f"SMPL export maps HumanML3D's 22 joints; this motion is {base.skeleton.name}")
    rest = smpl_rest_joints(model, gender)[: HUMANML3D.n_joints]
    parents = HUMANML3D.parents
    dirs = np.zeros_like(rest)
    for j, p in enumerate(parents):
        if p >= 0:
            d = rest[j] - rest[p]
            dirs[j] = d / max(float(np.linalg.norm(d)), 1e-9)
    tree = RigSkeleton(HUMANML3D.joint_names, tuple(parents), dirs)
    rig = fit_rig(base.joints, tree, "mean", fit_branches=False)  # the template's shape, the motion's lengths
    local = rig.local_rotations.copy()
    root = rig.root_positions
    if up == "z":
        local[:, 0] = Y_TO_Z_UP @ local[:, 0]
        root = root @ Y_TO_Z_UP.T
    t = rig.frames
    poses = np.zeros((t, SMPL_JOINTS, 3))
    poses[:, : HUMANML3D.n_joints] = Rotation.from_matrix(local.reshape(-1, 3, 3)).as_rotvec().reshape(t, -1, 3)
    return {
        "poses": poses.reshape(t, -1).astype(np.float32),
        # SMPL turns the body about its rest pelvis J0, then adds trans: pelvis = J0 + trans.
        "trans": (root - rest[0]).astype(np.float32),
        "betas": np.zeros(10, np.float32),
        "mocap_framerate": np.array(base.fps, np.float64),
        "gender": np.array(gender),
        "up": np.array(up),
    }


def save_smpl(params: dict[str, np.ndarray], path: str | Path) -> Path:
    """Write parameters as an ``.npz`` (atomically; no pickles)."""
    with atomic_path(Path(path), suffix=".npz") as tmp:
        np.savez(tmp, **params)
    return Path(path)


def write_smpl(source: Any, path: str | Path, **kwargs: Any) -> dict[str, np.ndarray]:
    """:func:`smpl_parameters` of ``source`` written to ``path``."""
    params = smpl_parameters(source, **kwargs)
    save_smpl(params, path)
    return params
