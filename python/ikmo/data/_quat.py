"""Vectorised unit-quaternion helpers (``w, x, y, z``, float64) for forward kinematics and resampling.

Euler angles are converted with scipy's ``Rotation``; what scipy does not vectorise over our
``[T, J]`` layout (products along a hierarchy, slerp between two frames) lives here.
"""

from __future__ import annotations

import numpy as np


def identity(shape: tuple[int, ...]) -> np.ndarray:
    q = np.zeros((*shape, 4))
    q[..., 0] = 1.0
    return q


def from_euler(order: str, angles_deg: np.ndarray, *, intrinsic: bool = True) -> np.ndarray:
    """Euler angles ``[..., len(order)]`` in degrees → quaternions ``[..., 4]``.

    Intrinsic (BVH's channel lists): ``"ZXY"`` is ``R = R_Z · R_X · R_Y``. Extrinsic (Acclaim's
    ``dof rx ry rz`` and ``axis ... XYZ``): the first listed rotation is applied first,
    ``R = R_Z · R_Y · R_X``.
    """
    from scipy.spatial.transform import Rotation

    lead = angles_deg.shape[:-1]
    flat = angles_deg.reshape(-1, len(order))
    seq = order.upper() if intrinsic else order.lower()
    xyzw = Rotation.from_euler(seq, flat, degrees=True).as_quat()
    return np.roll(xyzw, 1, axis=-1).reshape(*lead, 4)


def from_matrix(m: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return np.roll(Rotation.from_matrix(m).as_quat(), 1, axis=-1)


def mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        axis=-1,
    )


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v [..., 3]`` by unit quaternions ``q [..., 4]``."""
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Shortest-arc spherical interpolation; ``t`` broadcasts against ``q0[..., :1]``."""
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0.0, -q1, q1)
    dot = np.abs(dot)
    close = dot > 0.9995
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_theta = np.where(close, 1.0, np.sin(theta))
    s0 = np.where(close, 1.0 - t, np.sin((1.0 - t) * theta) / sin_theta)
    s1 = np.where(close, t, np.sin(t * theta) / sin_theta)
    out = s0 * q0 + s1 * q1
    return out / np.linalg.norm(out, axis=-1, keepdims=True)
