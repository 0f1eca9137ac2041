"""Motions longer than the model's window (up to 60 s): overlapping windows, each conditioned on
the end of the one before.

The motion is cut into windows of the model's length (196 frames) that overlap by
``OVERLAP_FRAMES``; a seam is put at every text segment's start, so each window has one text.
Window ``k`` is moved into the model's frame at its first frame (pelvis above the origin, facing
+Z, as :class:`ikmo.edit.Placement` does for an edit), its overlap with the motion so far is held
(the pelvis on every overlap frame, the poses as keyframes every 3rd of its last frames), the
spec's own controls in the window (trajectory, keyframes, joint paths) are moved into the window's
frame, and the generated window is moved back. The motion so far cross-fades into the new window
over the last ``BLEND_FRAMES`` of the overlap (smoothstep): that is the transition, 1 s, ending
where the new text's frames begin.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np
import torch

from ikmo.control import Controls
from ikmo.edit import JOIN_STEP, Placement
from ikmo.errors import SpecError

if TYPE_CHECKING:
    from ikmo.motion_file import MotionFile
    from ikmo.pipeline import GenerationOptions, IKMoPipeline
    from ikmo.spec import MotionSpec

#: Frames each window shares with the motion before it (2 s): what it is conditioned on.
OVERLAP_FRAMES = 40
#: Frames at the end of the overlap over which the motion so far cross-fades into the new window.
BLEND_FRAMES = 20


def plan_windows(length: int, window: int, seams: list[int]) -> list[tuple[int, int]]:
    """``[(a, b)]`` frame ranges of the windows: each of at most ``window`` frames, the first new
    frame of a window (``a + OVERLAP_FRAMES``, or 0) at every seam, overlaps of ``OVERLAP_FRAMES``."""
    if window <= OVERLAP_FRAMES + 1:
        raise SpecError(f"the model's window of {window} frames is too short for {OVERLAP_FRAMES} frames of overlap")
    cuts = sorted({s for s in seams if 0 < s < length})
    out, done = [], 0
    while done < length:
        a = 0 if done == 0 else done - OVERLAP_FRAMES
        stop = next((s for s in cuts if s > done), length)
        b = min(a + window, stop)
        out.append((a, b))
        done = b
    return out


def text_at(spec: MotionSpec, frame: int) -> str:
    """The text of the segment holding ``frame`` (the prompt where none does)."""
    for seg in spec.texts:
        if seg.start <= frame < seg.stop:
            return seg.text
    return spec.prompt


def window_controls(full: Controls, a: int, b: int, place: Placement, held: np.ndarray | None) -> Controls:
    """The controls of frames ``a..b-1`` in the window's frame, with the ``held`` joints
    ``[H, J, 3]`` (model frame) of its first ``H`` frames as pelvis points and, every
    ``JOIN_STEP``-th frame back from the last, as keyframe poses."""
    cut = full.select([0])
    arrays = {k: (None if v is None else v[0, a:b].clone()) for k, v in zip(
        ("traj", "traj_mask", "poses", "pose_mask", "joint_mask", "world_path", "world_path_mask", "body_path", "body_path_mask",
         "facing", "facing_mask"),
        cut._arrays(), strict=True)}  # fmt: skip

    def to_model(x: torch.Tensor) -> torch.Tensor:
        return torch.from_numpy(place.to_model(x.numpy()).astype(np.float32))

    arrays["traj"] = to_model(arrays["traj"]) * arrays["traj_mask"][:, None]
    arrays["poses"] = to_model(arrays["poses"])
    if arrays["world_path"] is not None:
        arrays["world_path"] = to_model(arrays["world_path"])
    if arrays["facing"] is not None:  # the window's frame is turned by the placement's yaw
        arrays["facing"] = arrays["facing"] - place.yaw
    if held is not None:
        h = len(held)
        arrays["traj"][:h] = torch.from_numpy(held[:, 0].astype(np.float32))
        arrays["traj_mask"][:h] = True
        for t in range(h - 1, -1, -JOIN_STEP):  # the whole overlap: the cross-fade then mixes near-equal motions
            arrays["poses"][t] = torch.from_numpy(held[t].astype(np.float32))
            arrays["pose_mask"][t] = True
            arrays["joint_mask"][t] = True
    return Controls(**{k: (None if v is None else v[None]) for k, v in arrays.items()})


def generate_long(pipeline: IKMoPipeline, spec: MotionSpec, *, seed: int, options: GenerationOptions) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """``(joints [T, J, 3], windows)``: the finished motion of a spec longer than the model's window."""
    window = pipeline.ckpt.model_cfg.max_frames
    full = spec.to_controls()
    windows = plan_windows(spec.length, window, [seg.start for seg in spec.texts])
    out = np.zeros((spec.length, full.poses.shape[2], 3), np.float64)
    done = 0
    for k, (a, b) in enumerate(windows):
        place = Placement(np.zeros(3), 0.0) if a == 0 else Placement.of(out[a])
        held = None if a == 0 else place.to_model(out[a:done])
        controls = window_controls(full, a, b, place, held)
        opts = replace(options, seed=seed + 7919 * k, seeds=None, callback=None)
        gen = pipeline.generate([text_at(spec, max(a, done))], [b - a], controls, opts)
        joints = place.to_world(gen.joints[0, : b - a])
        if a == 0:
            out[:b] = joints
        else:
            n = done - a
            x = np.clip((np.arange(n) - (n - BLEND_FRAMES) + 0.5) / BLEND_FRAMES, 0.0, 1.0)
            w = (x * x * (3 - 2 * x))[:, None, None]
            out[a:done] = (1 - w) * out[a:done] + w * joints[:n]
            out[done:b] = joints[n:]
        done = b
        if options.callback is not None:
            options.callback(k + 1, len(windows))
    return out.astype(np.float32), windows


def long_motion_file(pipeline: IKMoPipeline, spec: MotionSpec, *, seed: int, options: GenerationOptions) -> MotionFile:
    """The motion file of a long spec (see :func:`generate_long`)."""
    from ikmo import kinematics
    from ikmo.motion_file import MotionFile

    start = time.time()
    joints, windows = generate_long(pipeline, spec, seed=seed, options=options)
    c = spec.to_controls()
    arrays = {k: getattr(c, k)[0].numpy() for k in ("traj", "traj_mask", "poses", "pose_mask")}
    meta = {"generator": "ikmo", "seed": seed, "steps": options.steps, "windows": [list(w) for w in windows],
            "overlap_frames": OVERLAP_FRAMES, "transition_frames": BLEND_FRAMES, "rigid": True,
            "seconds_per_motion": time.time() - start, "spec": spec.model_dump(mode="json")}  # fmt: skip
    return MotionFile(
        joints=joints, skeleton=pipeline.skeleton.name, fps=pipeline.skeleton.fps, text=spec.prompt,
        traj=arrays["traj"], traj_mask=arrays["traj_mask"],
        poses=kinematics.align_pose(joints, arrays["poses"], arrays["pose_mask"], arrays["traj"], arrays["traj_mask"]),
        pose_mask=arrays["pose_mask"], joint_mask=c.pose_targets[0].numpy(), meta=meta,
    )  # fmt: skip
