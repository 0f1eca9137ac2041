"""The one door into the Rust extension ``ikmo._kin``: numpy-in/numpy-out wrappers.

Every function takes numpy arrays or CPU torch tensors, one sequence ``[T, ...]`` or a batch
``[B, T, ...]``, in any float dtype and memory layout; it checks shapes, names the argument
at fault in a :class:`~ikmo.errors.ShapeError` (a ``ValueError``), computes in float32 on all
cores with the GIL released, and returns arrays of the input's kind (torch in, torch out).
Errors raised by the kernels become :mod:`ikmo.errors` classes. Distances in metrics and
losses are in metres; joints and controls are in the skeleton's units (metres for
HumanML3D, millimetres for KIT). No other module imports ``ikmo._kin``.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from ikmo.errors import ShapeError, translate_kin_error
from ikmo.kinematics.losses import GuidanceResult
from ikmo.skeleton import Skeleton, for_joint_count, resolve

try:
    # IKMO_NO_RUST=1 takes the torch-only path of a machine without the extension (the GPU
    # recipe's dry run checks that path here).
    if os.environ.get("IKMO_NO_RUST", "") not in ("", "0"):
        raise ImportError("IKMO_NO_RUST is set")
    from ikmo import _kin
except ImportError:  # pragma: no cover - only without a built extension
    _kin = None


def available() -> bool:
    """Whether the compiled extension is loaded."""
    return _kin is not None


def _call(kernel: str, *args: Any, **kwargs: Any) -> Any:
    """``ikmo._kin.<kernel>(*args, **kwargs)`` with its errors translated."""
    if _kin is None:
        raise RuntimeError("ikmo's Rust extension (ikmo._kin) is not built; reinstall with `pip install .`")
    try:
        return getattr(_kin, kernel)(*args, **kwargs)
    except ValueError as e:
        raise translate_kin_error(e) from e


def has_joint_mask() -> bool:
    """Whether this build's guidance kernels take ``pose_joint_mask`` (per-joint keyframes)."""
    return _kin is not None and "pose_joint_mask" in (_kin.guidance_descend.__text_signature__ or "")


def num_threads() -> int:
    """Rust: the threads the kernels run on (rayon's pool)."""
    return int(_call("num_threads"))


def skeleton_table(name: str) -> dict[str, Any]:
    """The skeleton facts stored in Rust, as plain Python values (read by :mod:`ikmo.skeleton`)."""
    return _call("skeleton_table", name)


def _is_torch(x: Any) -> bool:
    return type(x).__module__.startswith("torch") and hasattr(x, "detach")


def _to_numpy(x: Any, name: str, dtype: type) -> np.ndarray:
    if _is_torch(x):
        if x.device.type != "cpu":
            raise ShapeError(
                f"{name}: the Rust kernels run on CPU tensors; got one on {x.device} "
                "(ikmo.kinematics.recover_from_ric and guidance_grad run on any device)"
            )
        x = x.detach().numpy()
    try:
        arr = np.asarray(x)
    except (TypeError, ValueError) as e:
        raise ShapeError(f"{name}: expected an array, got {type(x).__name__}") from e
    if dtype is bool:
        if arr.dtype != np.bool_:
            if not (np.issubdtype(arr.dtype, np.number) or arr.dtype == np.bool_):
                raise ShapeError(f"{name}: expected a boolean mask, got dtype {arr.dtype}")
            arr = arr != 0
        return arr
    if not np.issubdtype(arr.dtype, np.number) or np.issubdtype(arr.dtype, np.complexfloating):
        raise ShapeError(f"{name}: expected real numbers, got dtype {arr.dtype}")
    return arr.astype(np.float32, copy=False)


def _shape_str(trailing: tuple[int | str, ...]) -> str:
    return ", ".join(str(t) for t in trailing)


class _Batch:
    """Normalises a call's arrays to ``[B, T, ...]`` and restores the caller's layout after."""

    def __init__(self, primary: Any, name: str, trailing: tuple[int | str, ...]):
        self.torch = _is_torch(primary)
        arr = _to_numpy(primary, name, float)
        rank = len(trailing) + 1
        if arr.ndim == rank:
            self.lead: tuple[int, ...] = ()
        elif arr.ndim > rank:
            self.lead = arr.shape[: arr.ndim - rank]
        else:
            raise ShapeError(f"{name}: expected [T, {_shape_str(trailing)}] or [B, T, {_shape_str(trailing)}], got shape {arr.shape}")
        self.frames = arr.shape[len(self.lead)]
        if self.frames == 0:
            raise ShapeError(f"{name}: the sequence is empty (T = 0)")
        for got, want in zip(arr.shape[len(self.lead) + 1 :], trailing, strict=True):
            if isinstance(want, int) and got != want:
                raise ShapeError(
                    f"{name}: expected [..., T, {_shape_str(trailing)}], got shape {arr.shape}"
                )
        self.batch = int(np.prod(self.lead)) if self.lead else 1
        self.primary = arr.reshape((self.batch, self.frames, *arr.shape[len(self.lead) + 1 :]))

    @classmethod
    def of_joints(cls, joints: Any, name: str, skeleton: str | Skeleton | None) -> tuple[_Batch, Skeleton]:
        """For ``[..., T, J, 3]`` joints: the batch and the skeleton (named, or by joint count)."""
        arr = _to_numpy(joints, name, float)
        if arr.ndim < 3 or arr.shape[-1] != 3:
            raise ShapeError(f"{name}: expected [..., T, J, 3], got shape {arr.shape}")
        n_joints = arr.shape[-2]
        skel = for_joint_count(n_joints) if skeleton is None else resolve(skeleton)
        if skel.n_joints != n_joints:
            raise ShapeError(f"{name}: {n_joints} joints do not fit the {skel.name} skeleton ({skel.n_joints} joints)")
        return cls(joints, name, (n_joints, 3)), skel

    def take(self, x: Any, name: str, trailing: tuple[int, ...], dtype: type = float) -> np.ndarray:
        """Another argument, which must share the primary's ``[..., T]`` and end in ``trailing``."""
        arr = _to_numpy(x, name, dtype)
        want = (*self.lead, self.frames, *trailing)
        if arr.shape != want:
            raise ShapeError(f"{name}: expected shape {want}, got {arr.shape}")
        return arr.reshape((self.batch, self.frames, *trailing))

    def give(self, arr: np.ndarray) -> Any:
        """Restore the caller's leading dims and array kind."""
        tail = arr.shape[1:]
        return self._kind(arr.reshape((*self.lead, *tail)) if self.lead else arr[0])

    def per_sequence(self, out: np.ndarray) -> Any:
        """Per-sequence values ``[B]`` in the caller's leading dims (a 0-d array for one sequence)."""
        return self.rows(out[:, None])[..., 0]

    def rows(self, out: np.ndarray) -> Any:
        """Per-sequence rows ``[B, K]`` in the caller's leading dims."""
        return self._kind(out.reshape((*self.lead, out.shape[-1])) if self.lead else out[0])

    def _kind(self, out: np.ndarray) -> Any:
        if self.torch:
            import torch

            return torch.from_numpy(np.ascontiguousarray(out))
        return out


def _stats(mean: Any, std: Any, skel: Skeleton) -> tuple[np.ndarray, np.ndarray]:
    """The normalisation statistics as contiguous float32 ``[D]`` vectors."""
    out = []
    for name, v in (("mean", mean), ("std", std)):
        arr = _to_numpy(v, name, float).reshape(-1) if np.ndim(v) else None
        if arr is None or arr.shape != (skel.feature_dim,):
            raise ShapeError(f"{name}: expected shape ({skel.feature_dim},), got {np.shape(v)}")
        out.append(np.ascontiguousarray(arr))
    return out[0], out[1]


def recover_joints(features: Any, n_joints: int = 22, *, skeleton: str | Skeleton | None = None) -> Any:
    """Rust: features ``[..., T, 263]`` (or 251 with ``n_joints=21``) → global joints ``[..., T, J, 3]``.
    ``skeleton`` (preferred over ``n_joints``) names the layout outright."""
    skel = for_joint_count(n_joints) if skeleton is None else resolve(skeleton)
    n_joints = skel.n_joints
    arr = _to_numpy(features, "features", float)
    if arr.ndim < 2:
        raise ShapeError(f"features: expected [..., T, {skel.feature_dim}], got shape {arr.shape}")
    if arr.shape[-1] != skel.feature_dim:
        other = {263: 22, 251: 21}.get(arr.shape[-1])
        hint = f"; pass n_joints={other}" if other else ""
        raise ShapeError(
            f"features: last dimension must be {skel.feature_dim} for {n_joints} joints ({skel.name}), got {arr.shape[-1]}{hint}"
        )
    b = _Batch(features, "features", (skel.feature_dim,))
    return b.give(_call("recover_joints", b.primary, skel.name))


def features_from_joints(
    joints: Any,
    *,
    skeleton: str | Skeleton | None = None,
    target_offsets: Any = None,
    contact_threshold: float | None = None,
    return_joints: bool = False,
) -> Any:
    """Rust: global joints ``[..., T, 22, 3]`` → features ``[..., T-1, 263]`` (HumanML3D ``process_file``).

    ``target_offsets`` ``[J, 3]`` replaces the shipped target skeleton (required for KIT).
    With ``return_joints`` also returns the retargeted, floored, origin-centred, +Z-facing
    joints ``[..., T, J, 3]`` that the features encode (what :func:`recover_joints` gives back).
    """
    b, skel = _Batch.of_joints(joints, "joints", skeleton)
    if b.frames < 2:
        raise ShapeError(f"joints: needs at least 2 frames, got {b.frames}")
    offsets = None
    if target_offsets is not None:
        offsets = np.asarray(_to_numpy(target_offsets, "target_offsets", float), dtype=np.float64)
        if offsets.shape != (skel.n_joints, 3):
            raise ShapeError(f"target_offsets: expected shape ({skel.n_joints}, 3), got {offsets.shape}")
    feats, positions = _call("features_from_joints", b.primary, skel.name, offsets, contact_threshold)
    if return_joints:
        return b.give(feats.astype(np.float32)), b.give(positions.astype(np.float32))
    return b.give(feats.astype(np.float32))


def align_pose(gen_joints: Any, pose: Any, pose_mask: Any, traj: Any, traj_mask: Any) -> Any:
    """Rust: the paper's ``Align``, keyframe poses translated onto the trajectory point, or onto
    the generated root's x/z where the frame has no trajectory point. Frames without a pose are
    returned unchanged."""
    arr = _to_numpy(gen_joints, "gen_joints", float)
    if arr.ndim < 3 or arr.shape[-1] != 3:
        raise ShapeError(f"gen_joints: expected [..., T, J, 3], got shape {arr.shape}")
    j = arr.shape[-2]
    b = _Batch(gen_joints, "gen_joints", (j, 3))
    p = b.take(pose, "pose", (j, 3))
    pm = b.take(pose_mask, "pose_mask", (), bool)
    t = b.take(traj, "traj", (3,))
    tm = b.take(traj_mask, "traj_mask", (), bool)
    return b.give(_call("align_pose", b.primary, p, pm, t, tm))


def skating_ratio(joints: Any, lengths: Any = None, *, skeleton: str | Skeleton | None = None) -> Any:
    """Rust: the foot-skating ratio per sequence (``[B]``, or a scalar array for one sequence)."""
    b, skel = _Batch.of_joints(joints, "joints", skeleton)
    lens = None
    if lengths is not None:
        lens_arr = np.asarray(_to_numpy(lengths, "lengths", float)).reshape(-1)
        if lens_arr.shape != (b.batch,) or np.any(lens_arr != np.round(lens_arr)):
            raise ShapeError(f"lengths: expected {b.batch} integer lengths, got {np.asarray(lengths).shape}")
        lens = [int(v) for v in lens_arr]
    return b.per_sequence(_call("skating_ratio", b.primary, skel.name, lens))


def control_errors(joints: Any, hint: Any, mask: Any, *, skeleton: str | Skeleton | None = None) -> Any:
    """Rust: per-sequence rows ``(traj_fail_20cm, traj_fail_50cm, kps_fail_20cm, kps_fail_50cm, mean_err)``.

    ``mask`` is ``[..., T, J]`` or ``[..., T, J, 1]`` booleans marking controlled joint-frames.
    """
    b, skel = _Batch.of_joints(joints, "joints", skeleton)
    j = skel.n_joints
    h = b.take(hint, "hint", (j, 3))
    m_arr = _to_numpy(mask, "mask", bool)
    if m_arr.ndim >= 1 and m_arr.shape[-1] == 1 and m_arr.ndim == len(b.lead) + 3:
        m_arr = m_arr[..., 0]
    m = b.take(m_arr, "mask", (j,), bool)
    return b.rows(_call("control_errors", b.primary, h, m, skel.name))


def pose_dist(joints: Any, poses: Any, pose_mask: Any, *, skeleton: str | Skeleton | None = None) -> Any:
    """Rust: Pose Dist per sequence (m), the pelvis-centred mean joint distance at pose-controlled frames."""
    b, skel = _Batch.of_joints(joints, "joints", skeleton)
    p = b.take(poses, "poses", (skel.n_joints, 3))
    m = b.take(pose_mask, "pose_mask", (), bool)
    return b.per_sequence(_call("pose_dist", b.primary, p, m, skel.name))


def _joint_mask_kwargs(joint_mask: np.ndarray | None) -> dict[str, np.ndarray]:
    """``pose_joint_mask`` for a kernel: left out when every joint counts (the kernel's
    faster, bit-identical all-joints path)."""
    if joint_mask is None or bool(joint_mask.all()):
        return {}
    if not has_joint_mask():
        raise RuntimeError(
            "joint_mask: this build of ikmo._kin has no per-joint keyframes (pose_joint_mask); "
            "rebuild it with `pip install -e .`"
        )
    return {"pose_joint_mask": np.ascontiguousarray(joint_mask)}


def _path_kwargs(paths: dict[str, Any] | None, take: Any, n_joints: int) -> dict[str, np.ndarray]:
    """The kernels' joint-path arguments: the kinds with a target set, converted by ``take``."""
    out: dict[str, np.ndarray] = {}
    for kind in ("world_path", "body_path"):
        if not paths or paths.get(kind) is None:
            continue
        mask = paths[f"{kind}_mask"]
        if not bool(np.asarray(mask.cpu() if _is_torch(mask) else mask).any()):
            continue
        out[kind] = take(paths[kind], kind, (n_joints, 3), np.float32)
        out[f"{kind}_mask"] = take(mask, f"{kind}_mask", (n_joints,), bool)
    if out and not has_joint_paths():
        raise RuntimeError("joint paths: this build of ikmo._kin has no joint-path targets; rebuild it with `pip install -e .`")
    return out


def has_joint_paths() -> bool:
    """Whether this build's guidance kernels take joint-path targets (``world_path``/``body_path``)."""
    return _kin is not None and "world_path" in (_kin.guidance_descend.__text_signature__ or "")


def guidance_loss_grad(
    z: Any,
    mean: Any,
    std: Any,
    traj: Any,
    traj_mask: Any,
    pose: Any,
    pose_mask: Any,
    *,
    skeleton: str | Skeleton = "humanml3d",
    joint_mask: Any = None,
    paths: dict[str, Any] | None = None,
) -> GuidanceResult:
    """Rust: ``L_traj``, ``L_pose`` (with Align) and the gradient with respect to the normalised
    features ``z`` ``[B, T, D]`` of ``α L_traj + (1-α) L_pose``, α held constant. With
    ``joint_mask [B, T, J]`` only the joints it keeps count on a keyframe (their mean);
    ``paths``: joint-path targets (``world_path``/``body_path`` ``[B, T, J, 3]`` with their
    ``_mask`` ``[B, T, J]``), counted with the trajectory in ``L_traj``."""
    skel = resolve(skeleton)
    b = _Batch(z, "z", (skel.feature_dim,))
    mean_a, std_a = _stats(mean, std, skel)
    t = b.take(traj, "traj", (3,))
    tm = b.take(traj_mask, "traj_mask", (), bool)
    p = b.take(pose, "pose", (skel.n_joints, 3))
    pm = b.take(pose_mask, "pose_mask", (), bool)
    jm = None if joint_mask is None else b.take(joint_mask, "joint_mask", (skel.n_joints,), bool)
    extra = _path_kwargs(paths, lambda a, name, shape, dtype: b.take(a, name, shape, dtype), skel.n_joints)
    l_traj, l_pose, _alpha, grad = _call(
        "guidance_loss_grad", b.primary, mean_a, std_a, t, tm, p, pm, skel.name, **_joint_mask_kwargs(jm), **extra
    )
    return GuidanceResult(b.per_sequence(l_traj), b.per_sequence(l_pose), b.give(grad))


def joint_loss_grad(
    z: Any, mean: Any, std: Any, hint: Any, mask: Any, *, skeleton: str | Skeleton = "humanml3d"
) -> tuple[Any, Any]:
    """Rust: OmniControl's ``Σ m ‖joint − hint‖`` (m) per sequence and its gradient with respect to ``z``."""
    skel = resolve(skeleton)
    b = _Batch(z, "z", (skel.feature_dim,))
    mean_a, std_a = _stats(mean, std, skel)
    h = b.take(hint, "hint", (skel.n_joints, 3))
    m = b.take(mask, "mask", (skel.n_joints,), bool)
    loss, grad = _call("joint_loss_grad", b.primary, mean_a, std_a, h, m, skel.name)
    return b.per_sequence(loss), b.give(grad)


def guidance_descend(
    z: np.ndarray,
    mean: np.ndarray,
    std: np.ndarray,
    traj: np.ndarray,
    traj_mask: np.ndarray,
    pose: np.ndarray,
    pose_mask: np.ndarray,
    skeleton: str | Skeleton,
    step: np.ndarray,
    precondition: np.ndarray | None,
    iters: int,
    anneal: bool,
    smooth_frames: float = 0.0,
    *,
    joint_mask: np.ndarray | None = None,
    paths: dict[str, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Rust: the fused Motion Optimization loop (``ikmo_kin::descend``) on ``z`` (float32 ``[B, T, D]``, changed in place):
    ``(l_traj [B], l_pose [B])`` at the last iterate's gradient; ``paths`` as in :func:`guidance_loss_grad`."""
    skel = resolve(skeleton)
    extra = _path_kwargs(paths, lambda a, _name, _shape, dtype: np.ascontiguousarray(a, dtype=dtype), skel.n_joints)
    return _call(
        "guidance_descend", z, mean, std, traj, traj_mask, pose, pose_mask, skel.name, step, precondition, iters, anneal,
        smooth_frames, **_joint_mask_kwargs(joint_mask), **extra,
    )  # fmt: skip


def joint_descend(
    z: np.ndarray,
    mean: np.ndarray,
    std: np.ndarray,
    hint: np.ndarray,
    mask: np.ndarray,
    skeleton: str | Skeleton,
    step: np.ndarray,
    iters: int,
    anneal: bool,
    smooth_frames: float = 0.0,
) -> np.ndarray:
    """Rust: the fused loop of OmniControl's loss on ``z`` (changed in place): the loss ``[B]``."""
    return _call("joint_descend", z, mean, std, hint, mask, resolve(skeleton).name, step, iters, anneal, smooth_frames)


def plant_descend(legs: np.ndarray, planted: np.ndarray, rest: np.ndarray, movable: np.ndarray, step: float, bone_weight: float,
                  iters: int) -> np.ndarray:
    """Rust: foot planting's descent (:func:`ikmo.diffusion.foot_plant.plant_feet`) on leg
    chains ``legs [B, T, S, L, 3]`` (metres); returns the moved chains."""
    b, t, s, n, _ = legs.shape
    out = np.ascontiguousarray(legs, dtype=np.float32).reshape(b, t, s * n * 3).copy()
    _call("plant_descend", out, np.ascontiguousarray(planted, dtype=bool), np.ascontiguousarray(rest, dtype=np.float32).reshape(b, s * (n - 1)),
          np.ascontiguousarray(movable, dtype=bool), n, float(step), float(bone_weight), int(iters))  # fmt: skip
    return out.reshape(b, t, s, n, 3)
