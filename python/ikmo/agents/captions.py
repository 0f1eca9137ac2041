"""A 3D pose in words, from its geometry alone (posecode-style rules).

Like PoseScript's posecodes, each rule measures one thing in the body's own frame (angles of
knees, heights of hands relative to the head, feet relative to the pelvis, lean of the trunk)
and, past a threshold, contributes a phrase; the phrases are ordered body-first (posture and
legs, then arms) and joined. Left and right are the person's own. This lets keyframes feed the
text prompt without a vision LLM.
"""

from __future__ import annotations

import numpy as np

from ikmo.agents.geometry import check_pose, normalize, set_facing, standing_pelvis_height
from ikmo.skeleton import HUMANML3D

_J = {n: i for i, n in enumerate(HUMANML3D.joint_names)}
_GROUND = 0.09  # a foot joint this close to the floor is on it (ankles sit ~5 cm above it)


def _angle(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    """Angle at ``b`` in degrees (180 = straight)."""
    u, v = normalize(a - b), normalize(c - b)
    return float(np.degrees(np.arccos(np.clip(u @ v, -1, 1))))


def pose_phrases(pose: np.ndarray) -> list[str]:
    """The phrases describing a ``[22, 3]`` pose (metres, y above the floor), most salient first."""
    p = set_facing(check_pose(pose), 0.0)
    p[:, [0, 2]] -= p[0, [0, 2]]

    def j(name: str) -> np.ndarray:
        return p[_J[name]]

    h0 = standing_pelvis_height()
    pelvis_h = j("pelvis")[1]
    phrases: list[str] = []

    # Trunk: lean and lying.
    trunk = j("neck") - j("pelvis")
    lean = float(np.degrees(np.arccos(np.clip(normalize(trunk)[1], -1, 1))))
    lying = lean > 60 and pelvis_h < 0.45

    # Legs.
    def foot_height(side: str) -> float:
        return float(min(j(f"{side}_foot")[1], j(f"{side}_ankle")[1] - 0.05))

    knee = {s: _angle(j(f"{s}_hip"), j(f"{s}_knee"), j(f"{s}_ankle")) for s in ("left", "right")}
    lifted = {s: foot_height(s) > 0.25 for s in ("left", "right")}
    grounded = {s: foot_height(s) < _GROUND for s in ("left", "right")}
    legs: list[str] = []
    if lying:
        phrases.append("lying on the ground")
    elif pelvis_h < 0.35 and not any(grounded.values()):
        legs.append("sitting on the floor")
    elif min(j("left_knee")[1], j("right_knee")[1]) < 0.15 and pelvis_h < 0.8 * h0:
        both = max(j("left_knee")[1], j("right_knee")[1]) < 0.15
        side = "left" if j("left_knee")[1] < j("right_knee")[1] else "right"
        legs.append("kneeling" if both else f"kneeling on the {side} knee")
    else:
        for side in ("left", "right"):
            other = "right" if side == "left" else "left"
            if not (lifted[side] and grounded[other]):
                continue
            ankle = j(f"{side}_ankle")
            ahead = ankle[2] - j("pelvis")[2]
            out = abs(ankle[0] - j("pelvis")[0])
            high = foot_height(side) > 0.6
            knee_up = j(f"{side}_knee")[1] > j(f"{side}_hip")[1] - 0.15 and ankle[1] < j(f"{side}_knee")[1] - 0.2
            if knee_up:
                legs.append(f"{side} knee raised high")
            elif ahead > 0.35 and ahead >= out:
                legs.append(f"{'high ' if high else ''}kick forward with the {side} leg" if ahead > 0.5 else f"{side} leg kicked forward")
            elif out > 0.4:
                legs.append(f"{side} leg kicked out to the side")
            elif ahead < -0.3:
                legs.append(f"{side} leg stretched back")
            else:
                legs.append(f"standing on the {other} leg")
            break
        if not legs and all(grounded.values()):
            gap_z = j("left_ankle")[2] - j("right_ankle")[2]
            gap_x = abs(j("left_ankle")[0] - j("right_ankle")[0])
            front = "left" if gap_z > 0 else "right"
            if abs(gap_z) > 0.6 and knee[front] < 125 and pelvis_h < 0.85 * h0:
                legs.append(f"{'deep ' if pelvis_h < 0.7 * h0 else ''}lunge with the {front} leg forward")
            elif min(knee.values()) < 115 and pelvis_h < 0.75 * h0:
                legs.append("deep squat" if pelvis_h < 0.55 * h0 else "squatting")
            elif gap_x > 0.6:
                legs.append("feet wide apart")
            elif abs(gap_z) > 0.35:
                legs.append(f"mid-stride with the {front} foot forward")
            elif min(knee.values()) < 150:
                legs.append("knees bent")
    phrases += legs
    if not lying:
        if lean > 35 and trunk[2] > 0:
            phrases.append("bending forward deeply" if lean > 60 else "bending forward")
        elif lean > 20 and trunk[2] < 0:
            phrases.append("leaning back")
        elif lean > 20:
            phrases.append(f"leaning to the {'left' if trunk[0] > 0 else 'right'}")

    # Arms.
    arm = {}
    for side in ("left", "right"):
        w, s, e = j(f"{side}_wrist"), j(f"{side}_shoulder"), j(f"{side}_elbow")
        sign = 1 if side == "left" else -1
        if w[1] > j("head")[1] + 0.05:
            arm[side] = "raised above the head"
        elif np.linalg.norm(w - j("head")) < 0.2:
            arm[side] = "hand at the head"
        elif w[1] > s[1] + 0.1:
            arm[side] = "raised"
        elif np.linalg.norm(w - (j("spine3") + j("neck")) / 2) < 0.35 and abs(w[0] - j("spine3")[0]) < 0.2 and w[1] > j("pelvis")[1] + 0.15:
            arm[side] = "hand in front of the chest"
        elif abs(w[1] - s[1]) < 0.2 and sign * (w[0] - s[0]) > 0.4:
            arm[side] = "stretched out to the side"
        elif abs(w[1] - s[1]) < 0.25 and w[2] - s[2] > 0.35:
            arm[side] = "reaching forward"
        elif np.linalg.norm(w - j(f"{side}_hip")) < 0.15 and sign * (e[0] - s[0]) > 0.1:
            arm[side] = "hand on the hip"
        elif _angle(s, e, w) < 110 and w[1] > j("pelvis")[1]:
            arm[side] = "elbow bent"
        else:
            arm[side] = ""
    together = np.linalg.norm(j("left_wrist") - j("right_wrist")) < 0.15 and j("left_wrist")[2] > j("spine3")[2]
    if together and arm["left"] not in ("raised above the head",):
        phrases.append("hands together in front of the body")
    elif arm["left"] and arm["left"] == arm["right"]:
        plural = {
            "raised above the head": "both arms raised above the head",
            "hand at the head": "both hands at the head",
            "raised": "both arms raised",
            "stretched out to the side": "arms stretched out to the sides",
            "reaching forward": "both arms reaching forward",
            "hand on the hip": "hands on the hips",
            "elbow bent": "both elbows bent",
            "hand in front of the chest": "both hands in front of the chest",
        }
        phrases.append(plural[arm["left"]])
    else:
        for side in ("left", "right"):
            a = arm[side]
            if a.startswith("hand") or a.startswith("elbow"):
                phrases.append(f"{side} {a}")
            elif a:
                phrases.append(f"{side} arm {a}")
    return phrases


def describe_pose(pose: np.ndarray) -> str:
    """One phrase for a pose, e.g. ``"deep lunge with the left leg forward, both arms raised above the head"``."""
    phrases = pose_phrases(pose)
    if not phrases:
        return "standing upright with the arms at the sides"
    if not any(w in phrases[0] for w in ("lunge", "squat", "kneel", "sitting", "lying", "kick", "standing", "stride", "knee", "leg", "feet")):
        phrases.insert(0, "standing")
    return ", ".join(phrases)
