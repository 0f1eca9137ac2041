"""Which source joints become HumanML3D's 22: built-in maps for known rigs, and user map files.

A map gives, for each of the 22 HumanML3D joints, one source joint, a list of alternatives
(the first present wins) or a weighted blend of source joints (for rigs with fewer spine or
neck joints, or a collar bone that spans two SMPL joints). HumanML3D keeps only bone
*directions* (``process_file`` retargets lengths to its own skeleton), so a blend needs to put
the point on the right bone, not at the exact SMPL spot.

Source joints are positions where a bone starts (BVH ``JOINT``; for ASF, the bone's parent's
end); ``<name>_end`` is an ``End Site`` (ASF: the end of a bone without children). Names
match exactly, else ignoring case and a ``namespace:`` prefix (``mixamorig:Hips``).

A user map file is JSON, YAML or TOML::

    {"name": "my-rig", "units": "cm", "up": "y",
     "joints": {"pelvis": "Hips", "left_hip": "LeftUpLeg", ...,
                "spine3": {"Chest": 0.7, "Neck": 0.3}, "left_foot": ["LeftToe", "LeftToeBase"]}}

``units`` (``m``, ``cm``, ``mm``, ``in``, ``ft``, ``cmu`` or metres per unit), ``up`` (``y``,
``z``, ``-y`` ...) and ``fps`` are optional; without them units and up axis are measured.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from ikmo.errors import DataError

HUMANML3D_JOINTS = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle",
    "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head",
    "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
)  # fmt: skip

UNITS = {"m": 1.0, "dm": 0.1, "cm": 0.01, "mm": 0.001, "in": 0.0254, "ft": 0.3048, "cmu": 0.0254 / 0.45}
UP_AXES = ("y", "-y", "z", "-z", "x", "-x")

JointSpec = str | list[str] | dict[str, float]


class JointMap(BaseModel):
    """Source joint(s) for each HumanML3D joint, plus optional units, up axis and frame rate."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    description: str = ""
    joints: dict[str, JointSpec]
    units: str | float | None = None
    up: str | None = None
    fps: float | None = Field(default=None, gt=0)
    requires: tuple[str, ...] = ()  # extra names that must exist for auto-detection

    @field_validator("joints")
    @classmethod
    def _all_22(cls, v: dict[str, JointSpec]) -> dict[str, JointSpec]:
        missing = [j for j in HUMANML3D_JOINTS if j not in v]
        unknown = [j for j in v if j not in HUMANML3D_JOINTS]
        if missing or unknown:
            parts = []
            if missing:
                parts.append(f"missing {', '.join(missing)}")
            if unknown:
                parts.append(f"unknown {', '.join(unknown)} (the HumanML3D joints are {', '.join(HUMANML3D_JOINTS)})")
            raise ValueError("; ".join(parts))
        for joint, spec in v.items():
            if isinstance(spec, dict):
                if not spec or any(w <= 0 for w in spec.values()):
                    raise ValueError(f"{joint}: blend weights must be positive")
                if abs(sum(spec.values()) - 1.0) > 1e-6:
                    raise ValueError(f"{joint}: blend weights must sum to 1, got {sum(spec.values()):g}")
            elif isinstance(spec, list) and not spec:
                raise ValueError(f"{joint}: empty list of alternatives")
        return v

    @field_validator("units")
    @classmethod
    def _units(cls, v: str | float | None) -> str | float | None:
        if isinstance(v, str) and v not in UNITS:
            raise ValueError(f"units must be one of {', '.join(UNITS)} or metres per unit, got {v!r}")
        if isinstance(v, float | int) and not v > 0:
            raise ValueError("units (metres per unit) must be positive")
        return v

    @field_validator("up")
    @classmethod
    def _up(cls, v: str | None) -> str | None:
        if v is not None and v.lower() not in UP_AXES:
            raise ValueError(f"up must be one of {', '.join(UP_AXES)}, got {v!r}")
        return v.lower() if v else v

    def resolve(self, names: tuple[str, ...]) -> tuple[dict[str, dict[str, float]], list[str]]:
        """Blend weights over the file's own joint names for each HumanML3D joint, and the names
        this map needs but the file lacks."""
        lookup = _NameLookup(names)
        out: dict[str, dict[str, float]] = {}
        missing: list[str] = []
        for joint in HUMANML3D_JOINTS:
            spec = self.joints[joint]
            if isinstance(spec, str):
                found = lookup.get(spec)
                if found is None:
                    missing.append(spec)
                else:
                    out[joint] = {found: 1.0}
            elif isinstance(spec, list):
                hit = next((h for h in (lookup.get(s) for s in spec) if h is not None), None)
                if hit is None:
                    missing.append(" or ".join(spec))
                else:
                    out[joint] = {hit: 1.0}
            else:
                blend: dict[str, float] = {}
                for s, w in spec.items():
                    found = lookup.get(s)
                    if found is None:
                        missing.append(s)
                    else:
                        blend[found] = w
                out[joint] = blend
        for req in self.requires:
            if lookup.get(req) is None:
                missing.append(req)
        return out, list(dict.fromkeys(missing))

    @property
    def metres_per_unit(self) -> float | None:
        if self.units is None:
            return None
        return UNITS[self.units] if isinstance(self.units, str) else float(self.units)


class _NameLookup:
    def __init__(self, names: tuple[str, ...]):
        self.exact = set(names)
        self.loose: dict[str, list[str]] = {}
        for n in names:
            self.loose.setdefault(_loose(n), []).append(n)

    def get(self, name: str) -> str | None:
        if name in self.exact:
            return name
        hits = self.loose.get(_loose(name), [])
        return hits[0] if len(hits) == 1 else None


def _loose(name: str) -> str:
    return name.rsplit(":", 1)[-1].lower()


def _lr(left: dict[str, JointSpec], swap: dict[str, str]) -> dict[str, JointSpec]:
    """A map's right side from its left side by renaming (``{"L": "R"}`` substring swaps)."""
    out: dict[str, JointSpec] = {}

    def flip(s: str) -> str:
        for a, b in swap.items():
            if a in s:
                return s.replace(a, b, 1)
        raise AssertionError(f"no left marker in {s}")

    for joint, spec in left.items():
        out[joint] = spec
        right = joint.replace("left_", "right_")
        if isinstance(spec, str):
            out[right] = flip(spec)
        elif isinstance(spec, list):
            out[right] = [flip(s) for s in spec]
        else:
            out[right] = {flip(s): w for s, w in spec.items()}
    return out


def _sided(center: dict[str, JointSpec], left: dict[str, JointSpec], swap: dict[str, str]) -> dict[str, JointSpec]:
    return {**center, **_lr(left, swap)}


BUILTIN_MAPS: tuple[JointMap, ...] = (
    JointMap(
        name="cmu-asf",
        description="CMU ASF/AMC, 31 bones (root, lhipjoint ... rthumb); a bone name is where that bone starts",
        joints=_sided(
            {"pelvis": "root", "spine1": "upperback", "spine2": "thorax", "spine3": "lowerneck",
             "neck": "upperneck", "head": {"head": 0.5, "head_end": 0.5}},
            {"left_hip": "lfemur", "left_knee": "ltibia", "left_ankle": "lfoot", "left_foot": "ltoes",
             "left_collar": {"lclavicle": 0.5, "lhumerus": 0.5}, "left_shoulder": "lhumerus",
             "left_elbow": "lradius", "left_wrist": "lwrist"},
            {"l": "r"},
        ),
    ),
    JointMap(
        name="cmu-bvh",
        description="CMU 31-joint BVH conversion (Hips, LHipJoint, LowerBack, Spine, Spine1, Neck1 ...); "
        "the conversion drops CMU's thorax bone, so the shoulders sit one bone lower than in the ASF",
        joints=_sided(
            {"pelvis": "Hips", "spine1": "Spine", "spine2": {"Spine": 0.3, "Spine1": 0.7}, "spine3": "Spine1",
             "neck": "Neck1", "head": {"Head": 0.5, "Head_end": 0.5}},
            {"left_hip": "LeftUpLeg", "left_knee": "LeftLeg", "left_ankle": "LeftFoot", "left_foot": "LeftToeBase",
             "left_collar": {"LeftShoulder": 0.5, "LeftArm": 0.5}, "left_shoulder": "LeftArm",
             "left_elbow": "LeftForeArm", "left_wrist": "LeftHand"},
            {"Left": "Right"},
        ),
        requires=("LHipJoint", "LowerBack", "Neck1"),
    ),
    JointMap(
        name="cmu-bvh-b",
        description="CMU 31-joint BVH, second naming (Hips, LHipJoint, LeftHip, LeftKnee, LeftAnkle, LeftToe, "
        "lowerback, Chest, Chest2, lowerneck, Neck, Head, LeftCollar, LeftShoulder, LeftElbow, LeftWrist ...)",
        joints=_sided(
            {"pelvis": "Hips", "spine1": "Chest", "spine2": {"Chest": 0.3, "Chest2": 0.7}, "spine3": "Chest2",
             "neck": "Neck", "head": {"Head": 0.5, "Head_end": 0.5}},
            {"left_hip": "LeftHip", "left_knee": "LeftKnee", "left_ankle": "LeftAnkle", "left_foot": "LeftToe",
             "left_collar": {"LeftCollar": 0.5, "LeftShoulder": 0.5}, "left_shoulder": "LeftShoulder",
             "left_elbow": "LeftElbow", "left_wrist": "LeftWrist"},
            {"Left": "Right"},
        ),
        requires=("LHipJoint", "lowerback"),
    ),
    JointMap(
        name="poser-43",
        description="43-joint Poser/Daz-style CMU retarget (hip, abdomen, chest, lCollar, lShldr, lThigh ..., "
        "fingers and eyes), as in the acRNN data",
        joints=_sided(
            {"pelvis": "hip", "spine1": {"hip": 0.4, "abdomen": 0.6}, "spine2": {"abdomen": 0.5, "chest": 0.5},
             "spine3": "chest", "neck": "neck", "head": "head"},
            {"left_hip": "lThigh", "left_knee": "lShin", "left_ankle": "lFoot", "left_foot": "lFoot_end",
             "left_collar": "lCollar", "left_shoulder": "lShldr", "left_elbow": "lForeArm", "left_wrist": "lHand"},
            {"lThigh": "rThigh", "lShin": "rShin", "lFoot": "rFoot", "lCollar": "rCollar", "lShldr": "rShldr",
             "lForeArm": "rForeArm", "lHand": "rHand"},
        ),
    ),
    JointMap(
        name="iclone-cc-base",
        description="Reallusion iClone / Character Creator CC_Base rig (CC_Base_Hip, CC_Base_L_Thigh ..., "
        "twist bones, fingers, face), optionally under RL_BoneRoot",
        joints=_sided(
            {"pelvis": "CC_Base_Pelvis", "spine1": "CC_Base_Spine01", "spine2": "CC_Base_Spine02",
             "spine3": {"CC_Base_Spine02": 0.75, "CC_Base_NeckTwist01": 0.25}, "neck": "CC_Base_NeckTwist01",
             "head": "CC_Base_Head"},
            {"left_hip": "CC_Base_L_Thigh", "left_knee": "CC_Base_L_Calf", "left_ankle": "CC_Base_L_Foot",
             "left_foot": "CC_Base_L_ToeBase", "left_collar": "CC_Base_L_Clavicle",
             "left_shoulder": "CC_Base_L_Upperarm", "left_elbow": "CC_Base_L_Forearm", "left_wrist": "CC_Base_L_Hand"},
            {"_L_": "_R_"},
        ),
    ),
    JointMap(
        name="bandai-namco",
        description="Bandai-Namco Research motion dataset rig (joint_Root, Hips, Spine, Chest, Neck, Head, "
        "Shoulder_L, UpperArm_L ..., Toes_L)",
        joints=_sided(
            {"pelvis": "Hips", "spine1": {"Hips": 0.2, "Spine": 0.8}, "spine2": "Chest",
             "spine3": {"Chest": 0.7, "Neck": 0.3}, "neck": "Neck", "head": "Head"},
            {"left_hip": "UpperLeg_L", "left_knee": "LowerLeg_L", "left_ankle": "Foot_L", "left_foot": "Toes_L",
             "left_collar": "Shoulder_L", "left_shoulder": "UpperArm_L", "left_elbow": "LowerArm_L",
             "left_wrist": "Hand_L"},
            {"_L": "_R"},
        ),
    ),
    JointMap(
        name="blender-19",
        description="Blender/Rigify-style 19-joint rig (pelvis, spine, spine.001, neck, face, shoulder.L, "
        "upper_arm.L, forearm.L, thigh.L, shin.L, foot.L; no hands or toes: End Sites stand in)",
        joints=_sided(
            {"pelvis": "pelvis", "spine1": {"spine": 0.45, "spine.001": 0.55},
             "spine2": {"spine.001": 0.8, "neck": 0.2}, "spine3": {"spine.001": 0.55, "neck": 0.45},
             "neck": "neck", "head": "face"},
            {"left_hip": "thigh.L", "left_knee": "shin.L", "left_ankle": "foot.L", "left_foot": "foot.L_end",
             "left_collar": {"shoulder.L": 0.5, "upper_arm.L": 0.5}, "left_shoulder": "upper_arm.L",
             "left_elbow": "forearm.L", "left_wrist": "forearm.L_end"},
            {".L": ".R"},
        ),
    ),
    JointMap(
        name="ikmo",
        description="ikmo's own BVH export (`ikmo export --rig default` or `smpl`): HumanML3D's 22 joint "
        "names (pelvis, left_hip ... right_wrist)",
        joints={name: name for name in HUMANML3D_JOINTS},
    ),
    JointMap(
        name="ue5",
        description="UE5 Mannequin bone names as ikmo's `--rig ue5` export writes them (pelvis, spine_01, "
        "spine_03, spine_05, neck_01, head, clavicle_l, upperarm_l, thigh_l, calf_l, foot_l, ball_l ...)",
        joints=_sided(
            {"pelvis": "pelvis", "spine1": "spine_01", "spine2": "spine_03", "spine3": "spine_05", "neck": "neck_01",
             "head": "head"},
            {"left_hip": "thigh_l", "left_knee": "calf_l", "left_ankle": "foot_l", "left_foot": "ball_l",
             "left_collar": "clavicle_l", "left_shoulder": "upperarm_l", "left_elbow": "lowerarm_l", "left_wrist": "hand_l"},
            {"_l": "_r"},
        ),
    ),
    JointMap(
        name="smpl-22",
        description="SMPL-like 22-joint names (LAFAN1, MoMask/HumanML3D BVH exports, Mixamo with or "
        "without the mixamorig: prefix): Hips, Spine, Spine1, Spine2, Neck, Head, LeftShoulder ...",
        joints=_sided(
            {"pelvis": "Hips", "spine1": "Spine", "spine2": "Spine1", "spine3": "Spine2", "neck": "Neck",
             "head": "Head"},
            {"left_hip": "LeftUpLeg", "left_knee": "LeftLeg", "left_ankle": "LeftFoot",
             "left_foot": ["LeftToe", "LeftToeBase"], "left_collar": "LeftShoulder", "left_shoulder": "LeftArm",
             "left_elbow": "LeftForeArm", "left_wrist": "LeftHand"},
            {"Left": "Right"},
        ),
    ),
)  # fmt: skip


def builtin_map(name: str) -> JointMap:
    for m in BUILTIN_MAPS:
        if m.name == name:
            return m
    raise DataError(f"no built-in joint map named {name!r} (have: {', '.join(m.name for m in BUILTIN_MAPS)})")


def load_map(path: str | os.PathLike[str]) -> JointMap:
    """A user map file (``.json``, ``.yaml``/``.yml`` or ``.toml``), validated."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise DataError(f"{p}: cannot read the joint map ({e.strerror or e})") from None
    try:
        if p.suffix.lower() in (".yaml", ".yml"):
            import yaml

            data = yaml.safe_load(text)
        elif p.suffix.lower() == ".toml":
            import tomllib

            data = tomllib.loads(text)
        else:
            data = json.loads(text)
    except Exception as e:  # the parsers raise their own error types
        raise DataError(f"{p}: not valid {p.suffix.lstrip('.') or 'JSON'}: {e}") from None
    if not isinstance(data, dict):
        raise DataError(f"{p}: a joint map is a mapping with 'joints' (see `ikmo data maps --show smpl-22`)")
    data.setdefault("name", p.stem)
    try:
        return JointMap.model_validate(data)
    except ValidationError as e:
        lines = "; ".join(f"{'.'.join(str(x) for x in err['loc'])}: {err['msg']}" for err in e.errors())
        raise DataError(f"{p}: invalid joint map: {lines}") from None


def choose_map(names: tuple[str, ...], source: Path, user: JointMap | None = None) -> tuple[JointMap, dict[str, dict[str, float]]]:
    """The user's map, or the first built-in map whose joints the file has."""
    if user is not None:
        resolved, missing = user.resolve(names)
        if missing:
            raise DataError(
                f"{source}: joint map {user.name!r} names joints the file lacks: {', '.join(missing[:8])}"
                f"{' ...' if len(missing) > 8 else ''} (the file has: {_preview(names)})"
            )
        return user, resolved
    best: tuple[int, str, list[str]] | None = None
    for m in BUILTIN_MAPS:
        resolved, missing = m.resolve(names)
        if not missing:
            return m, resolved
        if best is None or len(missing) < best[0]:
            best = (len(missing), m.name, missing)
    assert best is not None
    raise DataError(
        f"{source}: unknown skeleton: no built-in joint map fits its joints ({_preview(names)}); the closest, "
        f"{best[1]!r}, lacks {', '.join(best[2][:6])}. Pass a mapping file (--mapping FILE; "
        "`ikmo data maps --show smpl-22` prints one to start from)"
    )


def _preview(names: tuple[str, ...], n: int = 12) -> str:
    real = [x for x in names if not x.endswith("_end")]
    return ", ".join(real[:n]) + (f" ... ({len(real)} joints)" if len(real) > n else "")
