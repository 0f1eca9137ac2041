"""BVH export: the fitted rig as a Biovision hierarchy in the target rig's names, units and axes
(the default: ikmo's names, metres, Y up), at the motion's frame rate.

Every joint carries ``Zrotation Yrotation Xrotation`` (intrinsic, so the local rotation is
``Rz @ Ry @ Rx``, the usual mocap order); the root also carries its position. Leaves get an
``End Site`` along their own bone so importers can draw them.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from ikmo.export.common import FittedMotion, as_fitted
from ikmo.utils.atomic import write_text_atomic

ROTATION_CHANNELS = ("Zrotation", "Yrotation", "Xrotation")
_END_SITE_MIN_M = 0.05


def euler_channels(local_rotations: np.ndarray) -> np.ndarray:
    """[T, J, 3] degrees (z, y, x) of [T, J, 3, 3] local rotations, unwrapped along time."""
    t, j = local_rotations.shape[:2]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # gimbal lock: the angles stay exact, only not unique
        zyx = Rotation.from_matrix(local_rotations.reshape(-1, 3, 3)).as_euler("ZYX", degrees=True)
    return np.unwrap(zyx.reshape(t, j, 3), axis=0, period=360.0)


def bvh_text(source: FittedMotion | Any, *, precision: int = 6, **fit_kwargs: Any) -> str:
    """The BVH file of a motion (a :class:`FittedMotion`, ``MotionFile`` or joints array) as text."""
    fitted = as_fitted(source, **fit_kwargs)
    rig = fitted.file_rig()
    skel = rig.skeleton
    names = skel.joint_names
    children = [skel.children(j) for j in range(skel.n_joints)]
    fmt = f"{{:.{precision}f}}"

    def vec(v: np.ndarray) -> str:
        return " ".join(fmt.format(float(x) + 0.0) for x in v)  # + 0.0 turns -0.0 into 0.0

    lines = ["HIERARCHY"]

    def write_joint(j: int, depth: int) -> None:
        pad = "\t" * depth
        kind = "ROOT" if skel.parents[j] < 0 else "JOINT"
        lines.append(f"{pad}{kind} {names[j]}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}\tOFFSET {vec(rig.offsets[j])}")
        chans = (("Xposition", "Yposition", "Zposition") if skel.parents[j] < 0 else ()) + ROTATION_CHANNELS
        lines.append(f"{pad}\tCHANNELS {len(chans)} {' '.join(chans)}")
        for c in children[j]:
            write_joint(c, depth + 1)
        if not children[j]:
            lines.append(f"{pad}\tEnd Site")
            lines.append(f"{pad}\t{{")
            lines.append(f"{pad}\t\tOFFSET {vec(_end_site(rig.offsets[j], fitted.target.units_per_metre, fitted.target.axes[:, 1]))}")
            lines.append(f"{pad}\t}}")
        lines.append(f"{pad}}}")

    order: list[int] = []

    def visit(j: int) -> None:  # channel order in MOTION follows the hierarchy's depth-first order
        order.append(j)
        for c in children[j]:
            visit(c)

    write_joint(0, 0)
    visit(0)
    angles = euler_channels(rig.local_rotations)  # [T, J, 3]
    frame_values = np.concatenate([rig.root_positions, angles[:, order].reshape(rig.frames, -1)], axis=1)
    lines += ["MOTION", f"Frames: {rig.frames}", f"Frame Time: {1.0 / fitted.fps:.7f}"]
    lines += [vec(row) for row in frame_values]
    return "\n".join(lines) + "\n"


def _end_site(offset: np.ndarray, units_per_metre: float = 1.0, up: np.ndarray | None = None) -> np.ndarray:
    """A leaf's end point: half its own bone onwards, at least 5 cm, so importers draw a visible bone."""
    length = float(np.linalg.norm(offset))
    minimum = _END_SITE_MIN_M * units_per_metre
    if length < 1e-9:
        return (np.array([0.0, 1.0, 0.0]) if up is None else up) * minimum
    return offset / length * max(0.5 * length, minimum)


def write_bvh(source: FittedMotion | Any, path: str | Path, *, precision: int = 6, **fit_kwargs: Any) -> FittedMotion:
    """Write a motion as BVH (atomically); returns the fit so callers can report its error."""
    fitted = as_fitted(source, **fit_kwargs)
    write_text_atomic(path, bvh_text(fitted, precision=precision))
    return fitted
