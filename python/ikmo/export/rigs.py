"""Named target rigs for export: the joint names, rest pose, units and up axis other tools expect.

Every rig is HumanML3D's 22-joint tree (the motion has no fingers or twist bones) under another
rig's names, so a retargeter (Blender's, Unreal's IK Retargeter, Mixamo tooling) maps it bone
for bone. The rest pose is symmetric (:func:`ikmo.export.rig.symmetric_offsets`) on the
finished motion's own bone lengths.

==========  =======================  ======  =====  ==========================================
rig         names                    units   up     rest pose
==========  =======================  ======  =====  ==========================================
default     ikmo's (pelvis, ...)     m       +Y     T-pose
mixamo      mixamorig:Hips, ...      cm      +Y     T-pose (Mixamo's characters)
smpl        SMPL's 22 body joints    m       +Y     T-pose (SMPL's template)
ue5         UE5 Mannequin's bones    cm      +Z     A-pose (upper arms 45° down), faces −Y
==========  =======================  ======  =====  ==========================================
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ikmo.errors import ShapeError
from ikmo.export.rig import Rig, RigSkeleton
from ikmo.skeleton import HUMANML3D

# HumanML3D joint -> bone name, per rig (in HumanML3D's joint order).
_MIXAMO = (
    "Hips", "LeftUpLeg", "RightUpLeg", "Spine", "LeftLeg", "RightLeg", "Spine1", "LeftFoot", "RightFoot", "Spine2",
    "LeftToeBase", "RightToeBase", "Neck", "LeftShoulder", "RightShoulder", "Head", "LeftArm", "RightArm",
    "LeftForeArm", "RightForeArm", "LeftHand", "RightHand",
)  # fmt: skip
_UE5 = (
    "pelvis", "thigh_l", "thigh_r", "spine_01", "calf_l", "calf_r", "spine_03", "foot_l", "foot_r", "spine_05",
    "ball_l", "ball_r", "neck_01", "clavicle_l", "clavicle_r", "head", "upperarm_l", "upperarm_r", "lowerarm_l",
    "lowerarm_r", "hand_l", "hand_r",
)  # fmt: skip

# Motion axes (Y up) -> a Z-up file: (x, y, z) -> (x, -z, y), as Blender's importers turn Y-up files.
Y_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class TargetRig:
    """How a rig names, scales, orients and poses HumanML3D's 22 joints."""

    name: str
    joint_names: tuple[str, ...]
    units_per_metre: float = 1.0
    up: str = "y"
    arms_down_degrees: float = 0.0  # 0: T-pose; 45: an A-pose
    description: str = ""

    @property
    def axes(self) -> np.ndarray:
        """Motion axes -> the file's axes."""
        return Y_TO_Z_UP if self.up == "z" else np.eye(3)

    def rest_skeleton(self, base: RigSkeleton) -> RigSkeleton:
        """``base`` (ikmo's T-pose tree) with this rig's names and arm angle."""
        dirs = base.rest_directions.copy()
        if self.arms_down_degrees:
            a = np.radians(self.arms_down_degrees)
            names = HUMANML3D.joint_names
            for side, sign in (("left", 1.0), ("right", -1.0)):
                for joint in ("elbow", "wrist"):  # the upper arm and the forearm hang down by the angle
                    j = names.index(f"{side}_{joint}")
                    dirs[j] = np.array([sign * np.cos(a), -np.sin(a), 0.0])
        return RigSkeleton(self.joint_names, base.parents, dirs)

    def convert(self, rig: Rig) -> Rig:
        """A rig fitted in motion axes and metres, in this rig's axes and units (same motion)."""
        c = self.axes
        s = self.units_per_metre
        return replace(
            rig,
            offsets=rig.offsets @ c.T * s,
            root_positions=rig.root_positions @ c.T * s,
            local_rotations=c @ rig.local_rotations @ c.T,
        )


RIGS: dict[str, TargetRig] = {
    "default": TargetRig("default", HUMANML3D.joint_names, description="ikmo's joint names, metres, Y up, T-pose"),
    "mixamo": TargetRig("mixamo", tuple(f"mixamorig:{n}" for n in _MIXAMO), 100.0,
                        description="Mixamo's mixamorig: names, centimetres, Y up, T-pose"),
    "smpl": TargetRig("smpl", HUMANML3D.joint_names, description="SMPL's 22 body joints (its names), metres, Y up, T-pose"),
    "ue5": TargetRig("ue5", _UE5, 100.0, "z", 45.0,
                     description="the UE5 Mannequin's bone names, centimetres, Z up, A-pose (upper arms 45° down)"),
}  # fmt: skip


def target_rig(name: str) -> TargetRig:
    try:
        return RIGS[name]
    except KeyError:
        raise ShapeError(f"rig: expected one of {', '.join(RIGS)}, got {name!r}") from None
