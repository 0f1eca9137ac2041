"""Kinematics of the HumanML3D and KIT-ML skeletons: the one front for the Rust kernels of
``ikmo-kin`` and their differentiable torch twin.

The backend is picked once, at import: ``"rust"`` when the extension ``ikmo._kin`` loads,
``"torch"`` otherwise (:func:`backend`). Each function's docstring says what runs it:

* **Rust** (:mod:`ikmo.kinematics._rust`, numpy arrays or CPU tensors in, the same kind out,
  float32, all cores): :func:`recover_joints`, :func:`features_from_joints`,
  :func:`align_pose`, :func:`skating_ratio`, :func:`control_errors`, :func:`pose_dist`,
  :func:`guidance_loss_grad`, :func:`guidance_descend`, :func:`joint_descend`,
  :func:`num_threads`.
* **Torch twin** (:mod:`ikmo.kinematics.torch_twin`, any device, under autograd; imported on
  first use, so this package stays free of torch until then): :func:`recover_from_ric`,
  :func:`root_rotation_and_position`, :func:`qrot`, :func:`qinv`, :func:`align`,
  :func:`control_distances`, :func:`guidance_loss`, :func:`guidance_grad_torch`,
  :func:`joint_loss`, :func:`joint_loss_grad_torch`.
* **Either** (the Rust kernel for CPU tensors when it is built, the twin elsewhere):
  :func:`guidance_grad`, :func:`joint_loss_grad`; :func:`adaptive_alpha` is plain numpy/torch.
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import TYPE_CHECKING, Any

# ikmo.skeleton reads its tables through _rust: importing it first lets _rust, which needs the
# Skeleton class, finish loading before the skeleton module asks it for those tables.
from ikmo import skeleton as _skeleton  # noqa: F401
from ikmo.kinematics import _rust
from ikmo.kinematics._rust import (
    align_pose,
    control_errors,
    features_from_joints,
    guidance_descend,
    guidance_loss_grad,
    joint_descend,
    num_threads,
    pose_dist,
    recover_joints,
    skating_ratio,
)
from ikmo.kinematics.losses import GuidanceResult, adaptive_alpha
from ikmo.skeleton import Skeleton

if TYPE_CHECKING:
    from ikmo.kinematics.torch_twin import (
        GuidanceLosses,
        align,
        body_positions,
        control_distances,
        guidance_grad_torch,
        guidance_loss,
        joint_loss,
        joint_loss_grad_torch,
        path_distances,
        qinv,
        qrot,
        recover_from_ric,
        root_rotation_and_position,
    )

_BACKEND = "rust" if _rust.available() else "torch"

_TWIN = frozenset({
    "GuidanceLosses", "align", "body_positions", "control_distances", "guidance_grad_torch", "guidance_loss", "joint_loss",
    "joint_loss_grad_torch", "path_distances", "qinv", "qrot", "recover_from_ric", "root_rotation_and_position", "torch_twin",
})  # fmt: skip


def _twin() -> ModuleType:
    # importlib, not `from ikmo.kinematics import torch_twin`: that looks the name up on this
    # module first, which would call __getattr__ again.
    return importlib.import_module("ikmo.kinematics.torch_twin")


#: Names of 0.1's ``ikmo.kinematics`` module that 0.2 renamed, kept for one release.
_DEPRECATED = {"GuidanceGrad": "GuidanceResult", "guidance_grad_rust": "guidance_grad (backend='rust')"}


def __getattr__(name: str) -> Any:
    """The torch twin's names, imported on first use (it needs torch); 0.1's renamed names."""
    if name in _TWIN:
        twin = _twin()
        return twin if name == "torch_twin" else getattr(twin, name)
    if name in _DEPRECATED:
        import functools
        import warnings

        warnings.warn(f"ikmo.kinematics.{name} is deprecated: use {_DEPRECATED[name]}", DeprecationWarning, stacklevel=2)
        return GuidanceResult if name == "GuidanceGrad" else functools.partial(guidance_grad, backend="rust")
    raise AttributeError(f"module 'ikmo.kinematics' has no attribute {name!r}")


def backend() -> str:
    """``"rust"`` when the compiled extension is loaded, ``"torch"`` (the twin only) otherwise."""
    return _BACKEND


def _pick(z: Any, backend: str) -> str:
    """The backend a call on ``z`` takes: ``"auto"`` is Rust for CPU tensors when it is built."""
    if backend == "auto":
        return "rust" if _BACKEND == "rust" and z.device.type == "cpu" else "torch"
    if backend not in ("rust", "torch"):
        raise ValueError(f"backend: expected 'auto', 'rust' or 'torch', got {backend!r}")
    return backend


def guidance_grad(
    z, mean, std, traj, traj_mask, pose, pose_mask, skeleton: str | Skeleton = "humanml3d", backend: str = "auto",
    joint_mask=None, paths=None,
) -> GuidanceResult:  # fmt: skip
    """Motion Optimization losses ``[B]`` and gradient of torch tensors, in ``z``'s dtype: the
    fused Rust kernel (:func:`guidance_loss_grad`) on CPU when it is built, the torch twin's
    autograd (:func:`guidance_grad_torch`) elsewhere; ``backend`` ``"rust"`` or ``"torch"``
    forces one. ``joint_mask [B, T, J]`` keeps only some joints of each keyframe (default all);
    ``paths``: joint-path targets (:meth:`ikmo.control.Controls.path_arrays`)."""
    if _pick(z, backend) == "rust":
        res = guidance_loss_grad(
            z, mean, std, traj, traj_mask, pose, pose_mask, skeleton=skeleton, joint_mask=joint_mask, paths=paths
        )
        return GuidanceResult(*(v.to(z.dtype) for v in res))
    return _twin().guidance_grad_torch(z, mean, std, traj, traj_mask, pose, pose_mask, skeleton, joint_mask, paths)


def joint_loss_grad(
    z, mean, std, hint, mask, skeleton: str | Skeleton = "humanml3d", *, backend: str = "auto"
) -> tuple[Any, Any]:
    """OmniControl's guidance loss ``Σ m ‖joint − hint‖`` (m) per sequence and its gradient with
    respect to ``z [B, T, D]``: numpy in, the Rust kernel, numpy out; torch in, the Rust kernel
    on CPU when it is built and the torch twin's autograd elsewhere (``backend`` as in
    :func:`guidance_grad`), torch out in ``z``'s dtype."""
    if not _rust._is_torch(z):
        return _rust.joint_loss_grad(z, mean, std, hint, mask, skeleton=skeleton)
    if _pick(z, backend) == "rust":
        loss, grad = _rust.joint_loss_grad(z, mean, std, hint, mask, skeleton=skeleton)
        return loss.to(z.dtype), grad.to(z.dtype)
    return _twin().joint_loss_grad_torch(z, mean, std, hint, mask, skeleton)


__all__ = [
    "GuidanceLosses",
    "GuidanceResult",
    "adaptive_alpha",
    "align",
    "align_pose",
    "backend",
    "body_positions",
    "control_distances",
    "control_errors",
    "features_from_joints",
    "guidance_descend",
    "guidance_grad",
    "guidance_grad_torch",
    "guidance_loss",
    "guidance_loss_grad",
    "joint_descend",
    "joint_loss",
    "joint_loss_grad",
    "joint_loss_grad_torch",
    "num_threads",
    "path_distances",
    "pose_dist",
    "qinv",
    "qrot",
    "recover_from_ric",
    "recover_joints",
    "root_rotation_and_position",
    "skating_ratio",
]
