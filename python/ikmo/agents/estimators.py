"""Pose from an image (MediaPipe Pose, offline) or from SMPL parameters (smplx).

Every estimator returns a :class:`PoseEstimate` whose pose is on the HumanML3D target skeleton
(exact bone lengths), in HumanML3D axes (Y up; a person facing the camera faces +Z and their
left is +X), upright (camera roll and pitch removed), standing on the floor (y = 0), with the
pelvis above the origin. Its facing is left as seen from the camera; placing it in time and
turning it along a path is :mod:`ikmo.agents.keyframes`' job.

Pipeline for an image:

1. MediaPipe Pose (``static_image_mode=True, model_complexity=1``) finds the most prominent
   person; that person is masked out and the search repeated, so several people are counted
   and the largest one is used (the estimate says so).
2. Its 33 world landmarks (metres, hip-centred, camera axes x right, y down, z away) go to
   HumanML3D axes by ``(x, −y, −z)``, the paper's convention for its estimator's output.
3. The 22 joints are rebuilt bone by bone from the target skeleton's lengths: limbs follow the
   landmark directions (hip→knee→ankle→toe, shoulder→elbow→wrist), the bones no camera sees
   (pelvis→hips, spine, collars, neck, head) keep their real-data direction in a trunk frame
   that is interpolated between the hip line and the shoulder line, so twists carry over.
4. Upright: a standing person keeps the centre of mass above the feet, so when the feet are
   visible the "up" that puts the centre of mass over the supporting foot (or feet) replaces
   the camera's vertical; corrections above 30° are refused as implausible (sitting, lying,
   jumping) and the camera's vertical is kept, as it is when the feet are not visible.
5. Joints whose landmarks were not visible (cropped or occluded) are listed as guessed.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ikmo.agents.geometry import (
    RIGID_DIRECTIONS,
    assemble_from_directions,
    bone_directions,
    centre_of_mass,
    facing_yaw,
    frame_from,
    normalize,
    place_on_floor,
    rotation_between,
)
from ikmo.errors import MissingResourceError, SpecError
from ikmo.skeleton import HUMANML3D

J = {n: i for i, n in enumerate(HUMANML3D.joint_names)}

# MediaPipe Pose landmark indices (33).
MP = {
    "nose": 0, "left_ear": 7, "right_ear": 8,
    "left_shoulder": 11, "right_shoulder": 12, "left_elbow": 13, "right_elbow": 14,
    "left_wrist": 15, "right_wrist": 16, "left_hip": 23, "right_hip": 24,
    "left_knee": 25, "right_knee": 26, "left_ankle": 27, "right_ankle": 28,
    "left_heel": 29, "right_heel": 30, "left_foot_index": 31, "right_foot_index": 32,
}  # fmt: skip

# Which landmarks each HumanML3D joint's direction is read from (guessed if any is unseen).
_DEPENDS: dict[str, tuple[str, ...]] = {
    "pelvis": ("left_hip", "right_hip"),
    "left_hip": ("left_hip", "right_hip"),
    "right_hip": ("left_hip", "right_hip"),
    "spine1": ("left_hip", "right_hip", "left_shoulder", "right_shoulder"),
    "spine2": ("left_hip", "right_hip", "left_shoulder", "right_shoulder"),
    "spine3": ("left_hip", "right_hip", "left_shoulder", "right_shoulder"),
    "neck": ("left_shoulder", "right_shoulder"),
    "left_collar": ("left_shoulder", "right_shoulder"),
    "right_collar": ("left_shoulder", "right_shoulder"),
    "left_shoulder": ("left_shoulder", "right_shoulder"),
    "right_shoulder": ("left_shoulder", "right_shoulder"),
    "head": ("nose", "left_ear", "right_ear"),
    "left_knee": ("left_hip", "left_knee"),
    "right_knee": ("right_hip", "right_knee"),
    "left_ankle": ("left_knee", "left_ankle"),
    "right_ankle": ("right_knee", "right_ankle"),
    "left_foot": ("left_ankle", "left_foot_index"),
    "right_foot": ("right_ankle", "right_foot_index"),
    "left_elbow": ("left_shoulder", "left_elbow"),
    "right_elbow": ("right_shoulder", "right_elbow"),
    "left_wrist": ("left_elbow", "left_wrist"),
    "right_wrist": ("right_elbow", "right_wrist"),
}

MAX_UPRIGHT_CORRECTION_DEG = 30.0
VISIBILITY_THRESHOLD = 0.5


class NoPersonError(SpecError):
    """The image shows no person the estimator can find."""


class CroppedBodyError(SpecError):
    """Too little of the body is in the image to make a pose from."""


@dataclass
class PoseEstimate:
    """A pose read from an image or model parameters, and what the estimator had to guess."""

    pose: np.ndarray  # [22, 3] float32, HumanML3D skeleton and axes, upright, on the floor
    source: str
    estimator: str
    guessed_joints: list[str] = field(default_factory=list)
    people: int = 1
    notes: list[str] = field(default_factory=list)
    landmarks: np.ndarray | None = None  # [33, 3] MediaPipe world landmarks in HumanML3D axes (before uprighting)
    image_points: np.ndarray | None = None  # [33, 3] normalised image x, y and visibility
    upright_correction_deg: float = 0.0

    @property
    def facing(self) -> float:
        """Heading of the pose in radians (0: facing the camera)."""
        return facing_yaw(self.pose.astype(np.float64))

    @property
    def joint_mask(self) -> list[bool]:
        return [name not in self.guessed_joints for name in HUMANML3D.joint_names]


@runtime_checkable
class PoseEstimator(Protocol):
    """Anything that turns an image into a :class:`PoseEstimate`."""

    name: str

    def estimate(self, image: Any, *, source: str | None = None) -> PoseEstimate: ...


# --- landmarks → HumanML3D joints ------------------------------------------------------------


def mediapipe_to_humanml3d_axes(world: np.ndarray) -> np.ndarray:
    """MediaPipe world landmarks (x right, y down, z away from the camera) → HumanML3D axes: ``(x, −y, −z)``."""
    return np.asarray(world, dtype=np.float64) * np.array([1.0, -1.0, -1.0])


def landmarks_to_joints(landmarks: np.ndarray, visible: np.ndarray | None = None) -> tuple[np.ndarray, list[str]]:
    """Map 33 MediaPipe landmarks (HumanML3D axes, metres) to 22 HumanML3D joints.

    Returns the pose (exact target bone lengths, pelvis at the origin, not yet uprighted or on
    the floor) and the names of the joints whose landmarks were not visible.
    """
    L = np.asarray(landmarks, dtype=np.float64)
    if L.shape != (33, 3):
        raise SpecError(f"expected 33 MediaPipe landmarks × 3, got {L.shape}")
    vis = np.ones(33, dtype=bool) if visible is None else np.asarray(visible, dtype=bool)

    def lm(name: str) -> np.ndarray:
        return L[MP[name]]

    mid_hip = (lm("left_hip") + lm("right_hip")) / 2
    mid_sh = (lm("left_shoulder") + lm("right_shoulder")) / 2
    trunk_up = mid_sh - mid_hip
    pelvis_frame = frame_from(lm("left_hip") - lm("right_hip"), trunk_up)
    chest_frame = frame_from(lm("left_shoulder") - lm("right_shoulder"), trunk_up)
    mid_frame = frame_from(pelvis_frame[:, 0] + chest_frame[:, 0], trunk_up)
    mid_ear = (lm("left_ear") + lm("right_ear")) / 2
    head_frame = frame_from(lm("left_ear") - lm("right_ear"), mid_ear - mid_sh)

    frames = {
        "left_hip": pelvis_frame, "right_hip": pelvis_frame, "spine1": pelvis_frame,
        "spine2": mid_frame, "spine3": chest_frame, "neck": chest_frame,
        "left_collar": chest_frame, "right_collar": chest_frame,
        "left_shoulder": chest_frame, "right_shoulder": chest_frame, "head": head_frame,
    }  # fmt: skip
    limbs = {
        "left_knee": ("left_hip", "left_knee"), "right_knee": ("right_hip", "right_knee"),
        "left_ankle": ("left_knee", "left_ankle"), "right_ankle": ("right_knee", "right_ankle"),
        "left_foot": ("left_ankle", "left_foot_index"), "right_foot": ("right_ankle", "right_foot_index"),
        "left_elbow": ("left_shoulder", "left_elbow"), "right_elbow": ("right_shoulder", "right_elbow"),
        "left_wrist": ("left_elbow", "left_wrist"), "right_wrist": ("right_elbow", "right_wrist"),
    }  # fmt: skip
    dirs = np.zeros((HUMANML3D.n_joints, 3))
    for name, j in J.items():
        if name in frames:
            dirs[j] = frames[name] @ np.asarray(RIGID_DIRECTIONS[name])
        elif name in limbs:
            a, b = limbs[name]
            dirs[j] = normalize(lm(b) - lm(a))
    pose = assemble_from_directions(dirs)
    guessed = [name for name in HUMANML3D.joint_names if not all(vis[MP[d]] for d in _DEPENDS[name])]
    return pose, guessed


def upright(pose: np.ndarray, *, feet_visible: bool) -> tuple[np.ndarray, float, str | None]:
    """Remove camera roll/pitch: rotate about the pelvis so "up" is +Y.

    With the feet visible, up is the direction from the supporting foot (or feet) to the
    centre of mass (balance); otherwise the camera's vertical is kept. Returns the pose, the
    correction in degrees and a note when the estimate was not used.
    """
    if not feet_visible:
        return pose, 0.0, "feet not visible: assumed a level camera"
    up = np.array([0.0, 1.0, 0.0])
    feet = [J["left_ankle"], J["right_ankle"], J["left_foot"], J["right_foot"]]
    clearance = np.array([0.05, 0.05, 0.0, 0.0])
    estimate = up
    for _ in range(3):  # support depends on up, up on support
        heights = pose[feet] @ estimate - clearance
        support = [f for f, h in zip(feet, heights, strict=True) if h < heights.min() + 0.08]
        base = pose[support].mean(0)
        estimate = normalize(centre_of_mass(pose) - base)
    angle = float(np.degrees(np.arccos(np.clip(estimate @ up, -1, 1))))
    if angle > MAX_UPRIGHT_CORRECTION_DEG:
        return pose, 0.0, (
            f"the body does not stand balanced over its feet (would need a {angle:.0f}° correction): "
            "kept the camera's vertical (sitting, lying or jumping?)"
        )
    rotation = rotation_between(estimate, up)
    root = pose[0]
    return (pose - root) @ rotation.T + root, angle, None


def finish_pose(pose: np.ndarray) -> np.ndarray:
    """On the floor, pelvis above the origin, float32."""
    out = place_on_floor(pose)
    out[:, [0, 2]] -= out[0, [0, 2]]
    return out.astype(np.float32)


# --- MediaPipe ---------------------------------------------------------------------------------


def load_image(image: Any) -> tuple[np.ndarray, str]:
    """An RGB uint8 ``[H, W, 3]`` array and a label, from a path, PIL image or array (EXIF rotation applied)."""
    from PIL import Image, ImageOps, UnidentifiedImageError

    if isinstance(image, str | os.PathLike):
        path = Path(image)
        if not path.is_file():
            raise MissingResourceError(f"image {path} not found")
        try:
            with Image.open(path) as im:
                im.load()  # decode now: a truncated or corrupt file fails here, not later
                im = ImageOps.exif_transpose(im)
                return np.asarray(im.convert("RGB")), str(path)
        except UnidentifiedImageError:
            empty = " (the file is empty)" if path.stat().st_size == 0 else ""
            raise SpecError(f"{path} is not an image file PIL can read{empty}") from None
        except (OSError, SyntaxError, ValueError) as e:  # PIL's errors for truncated data and bad checksums
            raise SpecError(f"{path} is a damaged image that cannot be decoded ({e})") from None
    if isinstance(image, Image.Image):
        return np.asarray(image.convert("RGB")), "image"
    arr = np.asarray(image)
    if arr.ndim == 2:
        arr = np.repeat(arr[..., None], 3, axis=-1)
    if arr.ndim != 3 or arr.shape[-1] not in (3, 4):
        raise SpecError(f"expected an RGB image array [H, W, 3], got shape {arr.shape}")
    if arr.dtype != np.uint8:
        arr = np.clip(arr * (255 if arr.max() <= 1.0 else 1), 0, 255).astype(np.uint8)
    return np.ascontiguousarray(arr[..., :3]), "array"


@dataclass
class _Detection:
    world: np.ndarray  # [33, 3] MediaPipe world
    image: np.ndarray  # [33, 3] normalised x, y, visibility
    bbox: tuple[int, int, int, int]  # x0, y0, x1, y1 pixels of the visible landmarks

    @property
    def area(self) -> int:
        return (self.bbox[2] - self.bbox[0]) * (self.bbox[3] - self.bbox[1])


class MediaPipePoseEstimator:
    """MediaPipe Pose (ships its models in the wheel; fully offline). Needs ``ikmo[vision]``."""

    name = "mediapipe-pose-full"

    def __init__(self, *, max_people: int = 4, min_detection_confidence: float = 0.5) -> None:
        try:
            import mediapipe as mp
        except ImportError as e:  # pragma: no cover - depends on the environment
            raise MissingResourceError(
                "pose from images needs MediaPipe: pip install 'ikmo[vision]' (mediapipe==0.10.21, numpy<2)"
            ) from e
        self._mp = mp
        self.max_people = max_people
        self._pose = mp.solutions.pose.Pose(
            static_image_mode=True, model_complexity=1, min_detection_confidence=min_detection_confidence
        )

    def close(self) -> None:
        self._pose.close()

    def __enter__(self) -> MediaPipePoseEstimator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _detect(self, rgb: np.ndarray) -> _Detection | None:
        result = self._pose.process(rgb)
        if result.pose_world_landmarks is None or result.pose_landmarks is None:
            return None
        world = np.array([[p.x, p.y, p.z] for p in result.pose_world_landmarks.landmark])
        img = np.array([[p.x, p.y, p.visibility] for p in result.pose_landmarks.landmark])
        h, w = rgb.shape[:2]
        seen = img[:, 2] >= VISIBILITY_THRESHOLD
        pts = img[seen if seen.sum() >= 4 else slice(None), :2]
        x0, y0 = np.clip(pts.min(0) * (w, h), 0, (w, h)).astype(int)
        x1, y1 = np.clip(pts.max(0) * (w, h), 0, (w, h)).astype(int)
        return _Detection(world, img, (int(x0), int(y0), int(x1), int(y1)))

    def detect_people(self, rgb: np.ndarray) -> list[_Detection]:
        """Everyone MediaPipe finds, one at a time: each found person is greyed out before the next search."""
        work = rgb.copy()
        found: list[_Detection] = []
        h, w = rgb.shape[:2]
        fill = np.uint8(127)
        for _ in range(self.max_people):
            det = self._detect(work)
            if det is None:
                break
            x0, y0, x1, y1 = det.bbox
            pad_x, pad_y = int(0.1 * (x1 - x0)) + 2, int(0.1 * (y1 - y0)) + 2
            x0, y0, x1, y1 = max(x0 - pad_x, 0), max(y0 - pad_y, 0), min(x1 + pad_x, w), min(y1 + pad_y, h)
            if any(_overlap(det.bbox, d.bbox) > 0.5 for d in found):
                break  # the same person again (the grey box did not hide them)
            found.append(det)
            work[y0:y1, x0:x1] = fill
        return found

    def estimate(self, image: Any, *, source: str | None = None) -> PoseEstimate:
        rgb, label = load_image(image)
        label = source or label
        people = self.detect_people(rgb)
        if not people:
            raise NoPersonError(
                f"{label}: no person found. Use a photo where one person is clearly visible, ideally head to toe"
            )
        det = max(people, key=lambda d: d.area)
        notes = []
        if len(people) > 1:
            notes.append(f"{label}: found {len(people)} people; used the largest (box {det.bbox})")
        in_frame = (det.image[:, 0] >= 0) & (det.image[:, 0] <= 1) & (det.image[:, 1] >= 0) & (det.image[:, 1] <= 1)
        visible = (det.image[:, 2] >= VISIBILITY_THRESHOLD) & in_frame
        if not (visible[MP["left_shoulder"]] or visible[MP["right_shoulder"]]) and not (
            visible[MP["left_hip"]] or visible[MP["right_hip"]]
        ):
            raise CroppedBodyError(f"{label}: neither the shoulders nor the hips are visible; the torso must be in the picture")
        landmarks = mediapipe_to_humanml3d_axes(det.world)
        pose, guessed = landmarks_to_joints(landmarks, visible)
        feet_visible = all(visible[MP[n]] for n in ("left_ankle", "right_ankle", "left_foot_index", "right_foot_index"))
        pose, angle, note = upright(pose, feet_visible=feet_visible)
        if note:
            notes.append(f"{label}: {note}")
        if guessed:
            notes.append(f"{label}: not visible, guessed: {', '.join(guessed)}")
        return PoseEstimate(
            pose=finish_pose(pose),
            source=label,
            estimator=self.name,
            guessed_joints=guessed,
            people=len(people),
            notes=notes,
            landmarks=landmarks,
            image_points=det.image,
            upright_correction_deg=angle,
        )


def _overlap(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> float:
    """Intersection over the smaller box's area."""
    ix = max(0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0, min(a[3], b[3]) - max(a[1], b[1]))
    small = min((a[2] - a[0]) * (a[3] - a[1]), (b[2] - b[0]) * (b[3] - b[1]))
    return ix * iy / small if small > 0 else 0.0


# --- SMPL ---------------------------------------------------------------------------------------

SMPL_ENV = "IKMO_SMPL_DIR"


def find_smpl_model(model: str | os.PathLike[str] | None = None, gender: str = "neutral") -> Path:
    """The SMPL model file (``.npz``): the given file or folder, else ``$IKMO_SMPL_DIR``, else the cache."""
    from ikmo.paths import cache_dir

    names = [f"SMPL_{gender.upper()}.npz", f"smpl_{gender.lower()}.npz", f"basicModel_{gender[0].lower()}_lbs_10_207_0_v1.0.0.npz"]
    candidates: list[Path] = []
    if model is not None:
        p = Path(model)
        candidates += [p] if p.suffix else [p / n for n in names] + [p / "smpl" / n for n in names]
    else:
        if env := os.environ.get(SMPL_ENV):
            candidates += [Path(env) / n for n in names] + [Path(env) / "smpl" / n for n in names]
        candidates += [cache_dir() / "smpl" / n for n in names]
    for c in candidates:
        if c.is_file():
            if c.suffix == ".pkl":
                raise SpecError(
                    f"{c}: ikmo does not unpickle model files; convert it once to .npz "
                    "(np.savez with its v_template, shapedirs, posedirs, J_regressor (dense), weights, kintree_table, f)"
                )
            return c
    looked = ", ".join(str(c) for c in candidates)
    raise MissingResourceError(
        f"SMPL model file not found (looked in {looked}). SMPL is licensed per user: download it from the SMPL "
        f"website, convert it to .npz and pass --smpl-model or set {SMPL_ENV}"
    )


def load_smpl_params(source: str | os.PathLike[str] | Mapping[str, Any]) -> dict[str, np.ndarray]:
    """SMPL parameters from an ``.npz``/``.json`` file or a mapping: ``global_orient`` (3 axis-angle or
    3×3), ``body_pose`` (23×3 axis-angle, 69, or 23×3×3 matrices), optional ``betas`` (≤ 10)."""
    import json

    if isinstance(source, Mapping):
        data = dict(source)
        where = "SMPL parameters"
    else:
        path = Path(source)
        where = str(path)
        if not path.is_file():
            raise MissingResourceError(f"SMPL parameter file {path} not found")
        if path.suffix == ".json":
            data = json.loads(path.read_text(encoding="utf-8"))
        else:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
    missing = [k for k in ("global_orient", "body_pose") if k not in data]
    if missing:
        raise SpecError(f"{where}: missing SMPL key(s) {missing}; expected global_orient, body_pose and optionally betas")
    out = {}
    for key in ("global_orient", "body_pose", "betas"):
        if key in data:
            arr = np.asarray(data[key], dtype=np.float64)
            if not np.isfinite(arr).all():
                raise SpecError(f"{where}: {key} holds NaN or infinity")
            out[key] = arr
    out["global_orient"] = _to_axis_angle(out["global_orient"], 1, where, "global_orient")
    out["body_pose"] = _to_axis_angle(out["body_pose"], 23, where, "body_pose")
    betas = out.get("betas", np.zeros(10)).reshape(-1)
    if betas.size > 10:
        raise SpecError(f"{where}: betas has {betas.size} values; SMPL uses at most 10")
    out["betas"] = np.pad(betas, (0, 10 - betas.size))
    return out


def _to_axis_angle(arr: np.ndarray, n: int, where: str, key: str) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    a = np.asarray(arr, dtype=np.float64)
    a = a.reshape(-1, *a.shape[-2:]) if a.shape[-2:] == (3, 3) else a
    if a.shape[-2:] == (3, 3) and a.size == n * 9:
        return Rotation.from_matrix(a.reshape(n, 3, 3)).as_rotvec().reshape(n * 3)
    if a.size == n * 3:
        return a.reshape(n * 3)
    raise SpecError(f"{where}: {key} should hold {n} rotations (axis-angle {n}×3 or matrices {n}×3×3), got shape {np.shape(arr)}")


class SmplPoseEstimator:
    """SMPL parameters (e.g. from TokenHMR or any SMPL regressor) → a HumanML3D keyframe, via ``smplx``.

    ``camera_frame=True`` means the parameters are in a camera frame (y down, z away), as image
    regressors output them; the paper maps those joints by ``(x, −y, −z)``.
    """

    name = "smpl"

    def __init__(self, model: str | os.PathLike[str] | None = None, *, gender: str = "neutral", camera_frame: bool = True) -> None:
        try:
            import smplx  # noqa: F401
            import torch  # noqa: F401
        except ImportError as e:  # pragma: no cover - depends on the environment
            raise MissingResourceError("SMPL keyframes need smplx: pip install 'ikmo[smpl]'") from e
        self.model_path = find_smpl_model(model, gender)
        self.camera_frame = camera_frame
        self._model: Any = None

    def _load(self) -> Any:
        if self._model is None:
            import smplx
            from smplx.utils import Struct

            try:
                with np.load(self.model_path, allow_pickle=False) as z:
                    data = {k: z[k] for k in z.files}
            except ValueError as e:
                raise SpecError(f"{self.model_path}: holds pickled objects ({e}); save its arrays densely with np.savez") from None
            need = ["v_template", "shapedirs", "posedirs", "J_regressor", "weights", "kintree_table", "f"]
            missing = [k for k in need if k not in data]
            if missing:
                raise SpecError(f"{self.model_path}: not an SMPL model file (missing {missing})")
            self._model = smplx.SMPL(str(self.model_path), data_struct=Struct(**data))
        return self._model

    def joints(self, params: dict[str, np.ndarray]) -> np.ndarray:
        """The 22 body joints of SMPL for these parameters, in the parameters' own frame."""
        import torch

        model = self._load()
        with torch.no_grad():
            out = model(
                global_orient=torch.as_tensor(params["global_orient"][None], dtype=torch.float32),
                body_pose=torch.as_tensor(params["body_pose"][None], dtype=torch.float32),
                betas=torch.as_tensor(params["betas"][None], dtype=torch.float32),
            )
        return out.joints[0, : HUMANML3D.n_joints].numpy().astype(np.float64)

    def estimate(self, image: Any, *, source: str | None = None) -> PoseEstimate:
        """``image`` here is an SMPL parameter file or mapping (the regressor ran elsewhere)."""
        params = load_smpl_params(image)
        label = source or (str(image) if not isinstance(image, Mapping) else "SMPL parameters")
        joints = self.joints(params)
        if self.camera_frame:
            joints = joints * np.array([1.0, -1.0, -1.0])
        pose = assemble_from_directions(bone_directions(joints - joints[0]))
        pose, angle, note = upright(pose, feet_visible=True)
        notes = [f"{label}: {note}"] if note else []
        return PoseEstimate(
            pose=finish_pose(pose), source=label, estimator=f"smpl:{self.model_path.name}", notes=notes, upright_correction_deg=angle
        )


_DEFAULT: MediaPipePoseEstimator | None = None


def default_estimator() -> MediaPipePoseEstimator:
    """The shared offline image estimator (created on first use)."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = MediaPipePoseEstimator()
    return _DEFAULT
