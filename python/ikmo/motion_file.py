"""The ``.npz`` file ``ikmo generate`` writes and the viewer, exporters and Blender read.

One motion per file. Keys (all arrays; strings are 0-d unicode arrays):

=============  ==================  ==========================================================
key            shape / dtype       meaning
=============  ==================  ==========================================================
joints         [T, J, 3] float32   global joint positions (skeleton units; metres for HumanML3D)
features       [T, D] float32      de-normalised HumanML3D/KIT features (optional)
traj           [T, 3] float32      pelvis targets used as controls (zeros where unmasked)
traj_mask      [T] bool            frames with a trajectory target
poses          [T, J, 3] float32   keyframe poses used as controls, placed by Align
pose_mask      [T] bool            frames with a keyframe pose
joint_mask     [T, J] bool         the keyframe joints that were targets (guessed ones are not)
text           str                 the prompt
skeleton       str                 "humanml3d" or "kit"
fps            float               frame rate
meta           str                 JSON: model, seed, steps, guidance settings, provenance
=============  ==================  ==========================================================

Format version 2 (``meta["format_version"]``): ``joints`` are the finished motion (a rigid
skeleton, every post-processing step applied) and ``features`` recover to them exactly. Version
1 files (joints cleaned after the features were stored, no ``joint_mask``) still load.
"""

from __future__ import annotations

import io
import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ikmo.errors import DataError, ShapeError
from ikmo.skeleton import resolve
from ikmo.utils.atomic import atomic_path

FORMAT_VERSION = 2


@dataclass
class MotionFile:
    """A generated (or converted) motion with the controls that produced it."""

    joints: np.ndarray
    skeleton: str = "humanml3d"
    fps: float = 20.0
    text: str = ""
    features: np.ndarray | None = None
    traj: np.ndarray | None = None
    traj_mask: np.ndarray | None = None
    poses: np.ndarray | None = None
    pose_mask: np.ndarray | None = None
    joint_mask: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        skel = resolve(self.skeleton)
        self.joints = np.asarray(self.joints, dtype=np.float32)
        j = skel.n_joints
        if self.joints.ndim != 3 or self.joints.shape[1:] != (j, 3):
            raise ShapeError(f"joints: expected [T, {j}, 3] for {skel.name}, got {self.joints.shape}")
        t = self.frames
        if t == 0:
            raise ShapeError("joints: the motion has no frames")
        if not np.isfinite(self.joints).all():
            raise ShapeError("joints: contains NaN or infinity")
        if self.features is not None:
            self.features = np.asarray(self.features, dtype=np.float32)
            if self.features.shape != (t, skel.feature_dim):
                raise ShapeError(f"features: expected [{t}, {skel.feature_dim}], got {self.features.shape}")
        if self.traj is None:
            self.traj = np.zeros((t, 3), np.float32)
        if self.traj_mask is None:
            self.traj_mask = np.zeros(t, bool)
        if self.poses is None:
            self.poses = np.zeros((t, j, 3), np.float32)
        if self.pose_mask is None:
            self.pose_mask = np.zeros(t, bool)
        if self.joint_mask is None:
            self.joint_mask = np.ones((t, j), bool)
        self.traj = np.asarray(self.traj, np.float32)
        self.traj_mask = np.asarray(self.traj_mask, bool)
        self.poses = np.asarray(self.poses, np.float32)
        self.pose_mask = np.asarray(self.pose_mask, bool)
        self.joint_mask = np.asarray(self.joint_mask, bool)
        for name, arr, shape in (
            ("traj", self.traj, (t, 3)),
            ("traj_mask", self.traj_mask, (t,)),
            ("poses", self.poses, (t, j, 3)),
            ("pose_mask", self.pose_mask, (t,)),
            ("joint_mask", self.joint_mask, (t, j)),
        ):
            if arr.shape != shape:
                raise ShapeError(f"{name}: expected {list(shape)}, got {list(arr.shape)}")

    @property
    def frames(self) -> int:
        return int(self.joints.shape[0])

    def to_bytes(self) -> bytes:
        """The file's bytes (what :meth:`save` writes and ``ikmo serve`` sends)."""
        arrays: dict[str, np.ndarray] = {
            "joints": self.joints,
            "traj": self.traj,
            "traj_mask": self.traj_mask,
            "poses": self.poses,
            "pose_mask": self.pose_mask,
            "joint_mask": self.joint_mask,
            "text": np.array(self.text),
            "skeleton": np.array(self.skeleton),
            "fps": np.array(float(self.fps)),
            "meta": np.array(json.dumps({"format_version": FORMAT_VERSION, **self.meta})),
        }
        if self.features is not None:
            arrays["features"] = self.features
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **arrays)
        return buffer.getvalue()

    def save(self, path: str | Path) -> Path:
        """Write atomically to ``path`` (``.npz``)."""
        path = Path(path)
        data = self.to_bytes()
        with atomic_path(path, suffix=".npz") as tmp:
            tmp.write_bytes(data)
        return path

    @classmethod
    def load(cls, path: str | Path) -> MotionFile:
        """Read a file written by :meth:`save` (never unpickles)."""
        path = Path(path)
        if not path.is_file():
            raise DataError(f"{path}: no such motion file")
        try:
            data = path.read_bytes()
        except OSError as e:
            raise DataError(f"{path}: cannot read as an ikmo motion file: {e}") from None
        return cls.from_bytes(data, where=str(path))

    @classmethod
    def from_bytes(cls, data: bytes, *, where: str = "motion file") -> MotionFile:
        """Parse the bytes of a motion file (never unpickles); errors name ``where``."""
        try:
            with np.load(io.BytesIO(data), allow_pickle=False) as z:
                if "joints" not in z.files:
                    raise DataError(f"{where}: not an ikmo motion file (no 'joints' array; keys: {sorted(z.files)})")
                get = lambda k: z[k] if k in z.files else None  # noqa: E731
                meta = json.loads(str(z["meta"])) if "meta" in z.files else {}
                return cls(
                    joints=z["joints"],
                    skeleton=str(z["skeleton"]) if "skeleton" in z.files else "humanml3d",
                    fps=float(z["fps"]) if "fps" in z.files else 20.0,
                    text=str(z["text"]) if "text" in z.files else "",
                    features=get("features"),
                    traj=get("traj"),
                    traj_mask=get("traj_mask"),
                    poses=get("poses"),
                    pose_mask=get("pose_mask"),
                    joint_mask=get("joint_mask"),
                    meta=meta,
                )
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as e:
            if isinstance(e, (DataError, ShapeError)):
                raise
            raise DataError(f"{where}: cannot read as an ikmo motion file: {e}") from None
