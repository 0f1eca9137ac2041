"""What every exporter shares: turn a motion into a fitted rig in metres, and report how close it is."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from ikmo.errors import NonFiniteError, ShapeError
from ikmo.export.rig import Rig, RigSkeleton, fit_rig
from ikmo.export.rigs import RIGS, TargetRig, target_rig
from ikmo.motion_file import MotionFile
from ikmo.skeleton import Skeleton, for_joint_count, resolve

LENGTH_MODES = ("mean", "first")


@cache
def rig_skeleton(skeleton: str | Skeleton) -> RigSkeleton:
    """The rig tree (T-pose rest directions) of an ikmo skeleton."""
    skel = resolve(skeleton)
    return RigSkeleton.from_table(skel.joint_names, skel.parents, skel.raw_offsets, skel.chains)


@dataclass(frozen=True)
class FittedMotion:
    """A motion ready to export: the fitted rig, the source joints in metres and the frame rate."""

    rig: Rig
    joints: np.ndarray  # [T, J, 3] the source positions, metres
    fps: float
    skeleton: Skeleton
    text: str = ""
    traj: np.ndarray | None = None  # [T, 3] metres
    traj_mask: np.ndarray | None = None
    pose_mask: np.ndarray | None = None
    target: TargetRig = RIGS["default"]  # names, units, axes and rest pose of the written files

    def file_rig(self) -> Rig:
        """The rig in the target's axes and units (BVH, FBX); ``rig`` stays in metres, Y up."""
        return self.target.convert(self.rig)

    def errors(self) -> np.ndarray:
        """[T, J] distance (metres) between the rig's joints and the source joints."""
        return np.linalg.norm(self.rig.joint_positions() - self.joints, axis=-1)

    def summary(self) -> dict[str, float]:
        e = self.errors()
        return {"max_error_m": float(e.max()), "mean_error_m": float(e.mean()), "frames": float(self.rig.frames)}


def fit_motion(
    source: MotionFile | np.ndarray | Any,
    *,
    skeleton: str | Skeleton | None = None,
    fps: float | None = None,
    lengths: str = "mean",
    rig: str = "default",
    symmetric: bool = True,
) -> FittedMotion:
    """Fit a rig to a :class:`MotionFile` or a joints array ``[T, J, 3]`` (skeleton units).

    ``skeleton`` defaults to the file's, or for an array the one with that many joints;
    ``fps`` to the file's or the skeleton's. Joints are converted to metres (KIT is in mm).
    ``rig`` names the target (:data:`ikmo.export.rigs.RIGS`); its rest pose is made left/right
    symmetric unless ``symmetric`` is off (then it follows the motion's own shape exactly).
    """
    target = target_rig(rig)
    if lengths not in LENGTH_MODES:
        raise ShapeError(f"lengths: expected one of {LENGTH_MODES}, got {lengths!r}")
    extras: dict[str, Any] = {}
    if isinstance(source, MotionFile):
        skel = resolve(skeleton or source.skeleton)
        joints = source.joints
        fps = float(fps or source.fps)
        extras = {"text": source.text, "traj": source.traj, "traj_mask": source.traj_mask, "pose_mask": source.pose_mask}
    else:
        try:
            joints = np.asarray(source, dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise ShapeError(f"joints: expected an array [T, J, 3], got {type(source).__name__}") from e
        if joints.ndim != 3 or joints.shape[-1] != 3:
            raise ShapeError(f"joints: expected [T, J, 3], got shape {list(joints.shape)}")
        skel = resolve(skeleton) if skeleton is not None else for_joint_count(joints.shape[1])
        if joints.shape[1] != skel.n_joints:
            raise ShapeError(f"joints: expected [T, {skel.n_joints}, 3] for {skel.name}, got {list(joints.shape)}")
        if joints.shape[0] == 0:
            raise ShapeError("joints: the motion has no frames")
        fps = float(fps or skel.fps)
    if not np.isfinite(joints).all():
        raise NonFiniteError("joints: contains NaN or infinity")
    if not fps > 0:
        raise ShapeError(f"fps: expected a positive frame rate, got {fps}")
    scale = 1.0 / skel.units_per_metre
    joints_m = np.asarray(joints, dtype=np.float64) * scale
    if extras.get("traj") is not None:
        extras["traj"] = np.asarray(extras["traj"], dtype=np.float64) * scale
    if target.name != "default" and skel.name != "humanml3d":
        raise ShapeError(f"rig {target.name!r}: named rigs map HumanML3D's 22 joints; this motion is {skel.name}")
    tree = rig_skeleton(skel) if target.name == "default" else target.rest_skeleton(rig_skeleton(skel))
    fitted = fit_rig(joints_m, tree, lengths, symmetric=symmetric)
    return FittedMotion(rig=fitted, joints=joints_m, fps=fps, skeleton=skel, target=target, **extras)


def export_motion(
    source: MotionFile | np.ndarray,
    *,
    bvh: str | Path | None = None,
    glb: str | Path | None = None,
    png: str | Path | None = None,
    fbx: str | Path | None = None,
    lengths: str = "mean",
    rig: str = "default",
) -> dict[str, Any]:
    """Write any of BVH, GLB, FBX (through Blender's exporter, needs ``bpy``) and a paper-style
    PNG for one motion on the target ``rig``; returns the fit's error summary.

    This is what ``ikmo export`` and the ``--bvh/--glb`` flags of ``ikmo generate`` call.
    """
    fitted = fit_motion(source, lengths=lengths, rig=rig)
    written: list[str] = []
    if bvh is not None:
        from ikmo.export.bvh import write_bvh

        write_bvh(fitted, bvh)
        written.append(str(bvh))
    if glb is not None:
        from ikmo.export.gltf import write_glb

        write_glb(fitted, glb)
        written.append(str(glb))
    if fbx is not None:
        from ikmo.export.fbx import write_fbx

        write_fbx(fitted, fbx)
        written.append(str(fbx))
    if png is not None:
        from ikmo.render import render_motion_png

        motion = source if isinstance(source, MotionFile) else MotionFile(joints=source, skeleton=fitted.skeleton.name)
        render_motion_png(motion, png)
        written.append(str(png))
    return {**fitted.summary(), "written": written}


def as_fitted(source: FittedMotion | MotionFile | np.ndarray, **kwargs: Any) -> FittedMotion:
    """Accept an already fitted motion, or fit one."""
    return source if isinstance(source, FittedMotion) else fit_motion(source, **kwargs)
