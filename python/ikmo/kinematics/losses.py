"""What both backends' Motion Optimization losses share: the adaptive weight and the result
of a gradient call (kept free of torch and of the extension, so either side imports it)."""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np


def adaptive_alpha(l_traj: Any, l_pose: Any) -> Any:
    """The paper's weight ``α = L_traj / (L_traj + L_pose)`` (½ where both are zero), of numpy
    arrays or torch tensors. The Python definition, used by the torch twin; the Rust kernels
    compute the same in ``ikmo_kin::guidance::adaptive_alpha``."""
    if type(l_traj).__module__.startswith("torch"):
        import torch

        where = torch.where
    else:
        where = np.where
    total = l_traj + l_pose
    return where(total > 0, l_traj / where(total > 0, total, 1), 0.5)


class GuidanceResult(NamedTuple):
    """Losses ``[B]`` (m) and ``∂(α L_traj + (1-α) L_pose)/∂z`` shaped like ``z`` (α held constant)."""

    l_traj: Any
    l_pose: Any
    grad: Any
