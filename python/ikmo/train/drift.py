"""Root drift augmentation for the control task: some noisy inputs are made from the clip with
its path bent away, while the target stays the clip itself.

Trained only on noised real clips, the ControlNet's gate learns that where the noisy motion's
path and the hint disagree the noisy motion is right (in training it always is: it is the truth
with noise, and the hint is only a guess between sparse points). In sampling the noisy motion
is the chain's own, and on motions unlike the training clips it drifts: the gate then closes
step after step (0.98 to 0.10 over the 8 steps on a held-out martial-arts clip) and the pelvis
ends metres from a path its hint walks to 3 cm (docs/training.md, "Why the learned control lost
unseen paths"). Here a share of the inputs turn at a constant extra rate and move at another
speed — a plausible motion on the wrong path, as the chain makes — so that disagreeing with
the hint stops meaning that the hint is wrong.
"""

from __future__ import annotations

import math

import torch

#: The largest extra turn over a clip (radians of body yaw, either way).
MAX_DRIFT_TURN = math.pi / 2

#: The speed factors a drifted clip moves at, drawn uniformly.
DRIFT_SPEED = (0.6, 1.4)


def drift_roots(x0: torch.Tensor, lengths: torch.Tensor, mean: torch.Tensor, std: torch.Tensor, share: float,
                generator: torch.Generator) -> torch.Tensor:  # fmt: skip
    """``x0 [B, T, D]`` (normalised) with the root of about ``share`` of its clips drifted: the
    rotation velocity (a half-angle per frame, HumanML3D's feature 0) raised by a constant that
    turns the body by up to :data:`MAX_DRIFT_TURN` over the clip, the velocities (features 1-2)
    scaled by a factor in :data:`DRIFT_SPEED`. The poses (in the body's own frame) are kept, so
    the drifted clip is the same movement walked along another path. A new tensor, or ``x0``
    itself when no clip is drawn."""
    b, t, _ = x0.shape
    picked = torch.rand(b, generator=generator) < share
    turn = (torch.rand(b, generator=generator) * 2 - 1) * MAX_DRIFT_TURN
    speed = DRIFT_SPEED[0] + torch.rand(b, generator=generator) * (DRIFT_SPEED[1] - DRIFT_SPEED[0])
    if not bool(picked.any()):
        return x0
    frames = lengths.to(x0.dtype).clamp(min=1)
    valid = (torch.arange(t)[None] < lengths[:, None]).to(x0.dtype)
    per_frame = (turn / 2 / frames)[:, None] * valid  # the feature holds half the body's turn
    root = x0[..., :3] * std[:3] + mean[:3]
    drifted = torch.stack([root[..., 0] + per_frame, root[..., 1] * speed[:, None], root[..., 2] * speed[:, None]], dim=-1)
    out = x0.clone()
    out[..., :3] = torch.where(picked[:, None, None], (drifted - mean[:3]) / std[:3], x0[..., :3])
    return out
