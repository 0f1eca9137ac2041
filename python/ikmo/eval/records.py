"""Per-motion measurements of an evaluation: every metric that is defined for one motion, as an
array with one value per motion, so methods run on the same motions and seeds can be compared
pair by pair (``ikmo.eval.stats``).

A motion is measured against the real motion its controls came from: control errors at the
controlled joint-frames (``ikmo.eval.controls``), realism (``ikmo.eval.realism``: jerk, feet on
the floor, bone lengths, keyframe jerk, foot skating) and in-betweening (the error of the
frames nobody controlled, world and pelvis-relative). Values are NaN where a metric does not
apply to a motion (no keyframe, every frame controlled).
"""

from __future__ import annotations

import numpy as np

from ikmo import kinematics
from ikmo.control import Controls
from ikmo.eval import realism
from ikmo.eval.controls import ROW_NAMES, control_targets
from ikmo.skeleton import Skeleton

#: Control errors: OmniControl's per-sequence rows (Traj.err and Loc.err are shares of
#: sequences with a miss over 20/50 cm; Avg.err the mean distance, metres).
CONTROL_KEYS = ("traj_err_20", "traj_err_50", "loc_err_20", "loc_err_50", "avg_err")
PELVIS_KEYS = ("pelvis_traj_err_50", "pelvis_avg_err")
REALISM_KEYS = ("skating_ratio", "jerk", "foot_penetration", "foot_float", "feet_below_floor", "bone_cv", "keyframe_jerk")
INBETWEEN_KEYS = ("inbetween_error", "inbetween_error_local")
PER_MOTION_KEYS = (*CONTROL_KEYS, *PELVIS_KEYS, "pose_dist", *REALISM_KEYS, *INBETWEEN_KEYS)

_ROW_TO_KEY = dict(zip(ROW_NAMES, CONTROL_KEYS, strict=True))


def _control_rows(joints: np.ndarray, hint: np.ndarray, mask: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    rows = np.asarray(kinematics.control_errors(joints, hint, mask, skeleton=skeleton), dtype=np.float64)
    return rows.reshape(joints.shape[0], len(ROW_NAMES))


def measure(joints: np.ndarray, real: np.ndarray, lengths: list[int], truth: Controls, skeleton: Skeleton) -> dict[str, np.ndarray]:
    """Every per-motion metric of ``joints [B, T, J, 3]`` (padded) against the real motions
    ``real`` (same shape) and their control targets ``truth``; ``{name: [B]}``."""
    b = joints.shape[0]
    joints = np.asarray(joints, dtype=np.float32)
    out: dict[str, np.ndarray] = {}
    hint, mask = control_targets(joints, truth)
    rows = _control_rows(joints, hint, mask, skeleton)
    for k, name in enumerate(ROW_NAMES):
        out[_ROW_TO_KEY[name]] = rows[:, k]
    pelvis = np.zeros_like(mask)
    pelvis[:, :, 0] = truth.traj_mask.numpy()
    prow = _control_rows(joints, hint, pelvis, skeleton)
    out["pelvis_traj_err_50"] = prow[:, 1]
    out["pelvis_avg_err"] = prow[:, 4]
    pm = truth.pose_mask.numpy()
    out["pose_dist"] = np.asarray(kinematics.pose_dist(joints, truth.poses.numpy(), pm, skeleton=skeleton), dtype=np.float64).reshape(b)
    out["skating_ratio"] = np.asarray(kinematics.skating_ratio(joints, np.asarray(lengths), skeleton=skeleton), dtype=np.float64).reshape(b)
    controlled = pm | truth.traj_mask.numpy()
    per: dict[str, list[float]] = {k: [] for k in ("keyframe_jerk", *INBETWEEN_KEYS)}
    for i, n in enumerate(int(v) for v in lengths):
        m, r = joints[i : i + 1, :n], real[i : i + 1, :n]
        per["keyframe_jerk"].append(realism.keyframe_jerk(m, pm[i : i + 1, :n], skeleton))
        ib = realism.inbetween_errors(m, r, controlled[i : i + 1, :n], skeleton)
        per["inbetween_error"].append(ib.global_error)
        per["inbetween_error_local"].append(ib.pelvis_relative_error)
    out.update({k: np.asarray(v, dtype=np.float64) for k, v in per.items()})
    out.update(body_realism(joints, lengths, skeleton))
    return {k: out[k] for k in PER_MOTION_KEYS}


def body_realism(joints: np.ndarray, lengths: list[int], skeleton: Skeleton) -> dict[str, np.ndarray]:
    """The realism metrics a motion has without any control: jerk, foot penetration and float,
    feet below the floor, bone-length CV per motion (``{name: [B]}``); real motions get them too
    (the noise floor)."""
    per: dict[str, list[float]] = {k: [] for k in ("jerk", "foot_penetration", "foot_float", "feet_below_floor", "bone_cv")}
    for i, n in enumerate(int(v) for v in lengths):
        m = joints[i : i + 1, :n]
        per["jerk"].append(realism.jerk(m, skeleton) if n >= 4 else np.nan)
        feet = realism.foot_contact_height(m, skeleton) if n >= 2 else realism.FootHeights(np.nan, np.nan, 0.0)
        per["foot_penetration"].append(feet.penetration)
        per["foot_float"].append(feet.floating)
        per["feet_below_floor"].append(realism.feet_below_floor(m, skeleton))
        per["bone_cv"].append(realism.bone_length_cv(m, skeleton).mean)
    return {k: np.asarray(v, dtype=np.float64) for k, v in per.items()}


def interpolation(real: np.ndarray, lengths: list[int], truth: Controls, skeleton: Skeleton) -> np.ndarray:
    """The "Interpolation" baseline's joints for each motion: the controls alone, linearly
    interpolated (``ikmo.eval.realism.interpolate_controls``)."""
    return realism.interpolate_controls(real, truth.traj_mask.numpy(), truth.pose_mask.numpy(), skeleton, lengths).astype(np.float32)
