"""Fast kinematics on CPU: the Rust kernels of ``ikmo-kin`` behind a numpy/torch front.

Every function takes numpy arrays or CPU torch tensors, one sequence ``[T, ...]`` or a batch
``[B, T, ...]``, in any float dtype and memory layout; it checks shapes, names the argument
at fault in a :class:`~ikmo.errors.ShapeError` (a ``ValueError``), computes in float32 on all
cores with the GIL released, and returns arrays of the input's kind (torch in, torch out).
Distances in metrics and losses are in metres; joints and controls are in the skeleton's
units (metres for HumanML3D, millimetres for KIT).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from ikmo.errors import NonFiniteError, ShapeError
from ikmo.skeleton import Skeleton, for_joint_count, get_skeleton, resolve

try:
    from ikmo import _kin
except ImportError:  # pragma: no cover - only without a built extension
    _kin = None


def backend() -> str:
    """``"rust"`` when the compiled extension is loaded, ``"missing"`` otherwise."""
    return "rust" if _kin is not None else "missing"


def _require() -> Any:
    if _kin is None:
        raise RuntimeError("ikmo's Rust extension (ikmo._kin) is not built; reinstall with `pip install .`")
    return _kin


def _is_torch(x: Any) -> bool:
    return type(x).__module__.startswith("torch") and hasattr(x, "detach")


def _to_numpy(x: Any, name: str, dtype: type) -> np.ndarray:
    if _is_torch(x):
        if x.device.type != "cpu":
            raise ShapeError(f"{name}: ikmo.kin runs on CPU tensors; got one on {x.device} (use ikmo.kinematics on GPU)")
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
        out = arr.reshape((*self.lead, *tail)) if self.lead else arr[0]
        if self.torch:
            import torch

            return torch.from_numpy(np.ascontiguousarray(out))
        return out


def _raise_from(e: ValueError) -> None:
    msg = str(e)
    if "non-finite" in msg:
        raise NonFiniteError(msg) from None
    raise ShapeError(msg) from None


def _skeleton_for(n_joints: int, skeleton: str | Skeleton | None, name: str) -> Skeleton:
    skel = for_joint_count(n_joints) if skeleton is None else resolve(skeleton)
    if skel.n_joints != n_joints:
        raise ShapeError(f"{name}: {n_joints} joints do not fit the {skel.name} skeleton ({skel.n_joints} joints)")
    return skel


def recover_joints(features: Any, n_joints: int = 22) -> Any:
    """Features ``[..., T, 263]`` (or 251 with ``n_joints=21``) → global joints ``[..., T, J, 3]``."""
    skel = for_joint_count(n_joints)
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
    try:
        out = _require().recover_joints(b.primary, skel.name)
    except ValueError as e:
        _raise_from(e)
    return b.give(out)


def features_from_joints(
    joints: Any,
    *,
    skeleton: str | Skeleton | None = None,
    target_offsets: Any = None,
    contact_threshold: float | None = None,
    return_joints: bool = False,
) -> Any:
    """Global joints ``[..., T, 22, 3]`` → features ``[..., T-1, 263]`` (HumanML3D ``process_file``).

    ``target_offsets`` ``[J, 3]`` replaces the shipped target skeleton (required for KIT).
    With ``return_joints`` also returns the retargeted, floored, origin-centred, +Z-facing
    joints ``[..., T, J, 3]`` that the features encode (what :func:`recover_joints` gives back).
    """
    arr = _to_numpy(joints, "joints", float)
    if arr.ndim < 3 or arr.shape[-1] != 3:
        raise ShapeError(f"joints: expected [..., T, J, 3], got shape {arr.shape}")
    skel = _skeleton_for(arr.shape[-2], skeleton, "joints")
    b = _Batch(joints, "joints", (skel.n_joints, 3))
    if b.frames < 2:
        raise ShapeError(f"joints: needs at least 2 frames, got {b.frames}")
    offsets = None
    if target_offsets is not None:
        offsets = np.asarray(_to_numpy(target_offsets, "target_offsets", float), dtype=np.float64)
        if offsets.shape != (skel.n_joints, 3):
            raise ShapeError(f"target_offsets: expected shape ({skel.n_joints}, 3), got {offsets.shape}")
    try:
        feats, positions = _require().features_from_joints(b.primary, skel.name, offsets, contact_threshold)
    except ValueError as e:
        _raise_from(e)
    if return_joints:
        return b.give(feats.astype(np.float32)), b.give(positions.astype(np.float32))
    return b.give(feats.astype(np.float32))


def align_pose(gen_joints: Any, pose: Any, pose_mask: Any, traj: Any, traj_mask: Any) -> Any:
    """The paper's ``Align``: keyframe poses translated onto the trajectory point, or onto the
    generated root's x/z where the frame has no trajectory point. Frames without a pose are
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
    try:
        out = _require().align_pose(b.primary, p, pm, t, tm)
    except ValueError as e:
        _raise_from(e)
    return b.give(out)


def skating_ratio(joints: Any, lengths: Any = None, *, skeleton: str | Skeleton | None = None) -> Any:
    """Foot-skating ratio per sequence (``[B]``, or a scalar array for one sequence)."""
    arr = _to_numpy(joints, "joints", float)
    if arr.ndim < 3 or arr.shape[-1] != 3:
        raise ShapeError(f"joints: expected [..., T, J, 3], got shape {arr.shape}")
    skel = _skeleton_for(arr.shape[-2], skeleton, "joints")
    b = _Batch(joints, "joints", (skel.n_joints, 3))
    lens = None
    if lengths is not None:
        lens_arr = np.asarray(_to_numpy(lengths, "lengths", float)).reshape(-1)
        if lens_arr.shape != (b.batch,) or np.any(lens_arr != np.round(lens_arr)):
            raise ShapeError(f"lengths: expected {b.batch} integer lengths, got {np.asarray(lengths).shape}")
        lens = [int(v) for v in lens_arr]
    try:
        out = _require().skating_ratio(b.primary, skel.name, lens)
    except ValueError as e:
        _raise_from(e)
    return _rows(b, out[:, None])[..., 0]


def control_errors(joints: Any, hint: Any, mask: Any, *, skeleton: str | Skeleton | None = None) -> Any:
    """Per-sequence rows ``(traj_fail_20cm, traj_fail_50cm, kps_fail_20cm, kps_fail_50cm, mean_err)``.

    ``mask`` is ``[..., T, J]`` or ``[..., T, J, 1]`` booleans marking controlled joint-frames.
    """
    arr = _to_numpy(joints, "joints", float)
    if arr.ndim < 3 or arr.shape[-1] != 3:
        raise ShapeError(f"joints: expected [..., T, J, 3], got shape {arr.shape}")
    skel = _skeleton_for(arr.shape[-2], skeleton, "joints")
    j = skel.n_joints
    b = _Batch(joints, "joints", (j, 3))
    h = b.take(hint, "hint", (j, 3))
    m_arr = _to_numpy(mask, "mask", bool)
    if m_arr.ndim >= 1 and m_arr.shape[-1] == 1 and m_arr.ndim == len(b.lead) + 3:
        m_arr = m_arr[..., 0]
    m = b.take(m_arr, "mask", (j,), bool)
    try:
        out = _require().control_errors(b.primary, h, m, skel.name)
    except ValueError as e:
        _raise_from(e)
    return _rows(b, out)


def _rows(b: _Batch, out: np.ndarray) -> Any:
    res = out.reshape((*b.lead, out.shape[-1])) if b.lead else out[0]
    if b.torch:
        import torch

        return torch.from_numpy(np.ascontiguousarray(res))
    return res


def pose_dist(joints: Any, poses: Any, pose_mask: Any, *, skeleton: str | Skeleton | None = None) -> Any:
    """Pose Dist per sequence (m): pelvis-centred mean joint distance at pose-controlled frames."""
    arr = _to_numpy(joints, "joints", float)
    if arr.ndim < 3 or arr.shape[-1] != 3:
        raise ShapeError(f"joints: expected [..., T, J, 3], got shape {arr.shape}")
    skel = _skeleton_for(arr.shape[-2], skeleton, "joints")
    b = _Batch(joints, "joints", (skel.n_joints, 3))
    p = b.take(poses, "poses", (skel.n_joints, 3))
    m = b.take(pose_mask, "pose_mask", (), bool)
    try:
        out = _require().pose_dist(b.primary, p, m, skel.name)
    except ValueError as e:
        _raise_from(e)
    res = _rows(b, out[:, None])
    return res[..., 0]


class GuidanceResult(NamedTuple):
    """Losses ``[B]`` (m) and ``∂(α L_traj + (1-α) L_pose)/∂z`` shaped like ``z``."""

    l_traj: Any
    l_pose: Any
    grad: Any


def adaptive_alpha(l_traj: Any, l_pose: Any) -> Any:
    """The paper's weight ``α = L_traj / (L_traj + L_pose)`` (½ where both are zero)."""
    total = l_traj + l_pose
    safe = np.where(np.asarray(total) > 0, total, 1.0)
    return np.where(np.asarray(total) > 0, l_traj / safe, 0.5)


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
) -> GuidanceResult:
    """``L_traj``, ``L_pose`` (with Align) and the gradient with respect to the normalised
    features ``z`` ``[B, T, D]`` of ``α L_traj + (1-α) L_pose``, α held constant."""
    skel = get_skeleton(skeleton) if isinstance(skeleton, str) else skeleton
    b = _Batch(z, "z", (skel.feature_dim,))
    mean_a = _to_numpy(mean, "mean", float).reshape(-1) if np.ndim(mean) else None
    std_a = _to_numpy(std, "std", float).reshape(-1) if np.ndim(std) else None
    for name, v in (("mean", mean_a), ("std", std_a)):
        if v is None or v.shape != (skel.feature_dim,):
            raise ShapeError(f"{name}: expected shape ({skel.feature_dim},), got {np.shape(mean if name == 'mean' else std)}")
    t = b.take(traj, "traj", (3,))
    tm = b.take(traj_mask, "traj_mask", (), bool)
    p = b.take(pose, "pose", (skel.n_joints, 3))
    pm = b.take(pose_mask, "pose_mask", (), bool)
    try:
        l_traj, l_pose, _alpha, grad = _require().guidance_loss_grad(
            b.primary, np.ascontiguousarray(mean_a), np.ascontiguousarray(std_a), t, tm, p, pm, skel.name
        )
    except ValueError as e:
        _raise_from(e)
    return GuidanceResult(_rows(b, l_traj[:, None])[..., 0], _rows(b, l_pose[:, None])[..., 0], b.give(grad))


def joint_loss_grad(
    z: Any, mean: Any, std: Any, hint: Any, mask: Any, *, skeleton: str | Skeleton = "humanml3d"
) -> tuple[Any, Any]:
    """OmniControl's guidance loss for the single-mechanism baseline, ``Σ m ‖joint − hint‖`` (m)
    over controlled joint-frames, and its gradient with respect to ``z [B, T, D]``."""
    skel = get_skeleton(skeleton) if isinstance(skeleton, str) else skeleton
    b = _Batch(z, "z", (skel.feature_dim,))
    mean_a = _to_numpy(mean, "mean", float).reshape(-1)
    std_a = _to_numpy(std, "std", float).reshape(-1)
    for name, v in (("mean", mean_a), ("std", std_a)):
        if v.shape != (skel.feature_dim,):
            raise ShapeError(f"{name}: expected shape ({skel.feature_dim},), got {v.shape}")
    h = b.take(hint, "hint", (skel.n_joints, 3))
    m = b.take(mask, "mask", (skel.n_joints,), bool)
    try:
        loss, grad = _require().joint_loss_grad(b.primary, np.ascontiguousarray(mean_a), np.ascontiguousarray(std_a), h, m, skel.name)
    except ValueError as e:
        _raise_from(e)
    return _rows(b, loss[:, None])[..., 0], b.give(grad)


__all__ = [
    "GuidanceResult",
    "adaptive_alpha",
    "align_pose",
    "backend",
    "control_errors",
    "features_from_joints",
    "guidance_loss_grad",
    "joint_loss_grad",
    "pose_dist",
    "recover_joints",
    "skating_ratio",
]
