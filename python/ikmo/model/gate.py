"""The ControlNet's output gate: per frame, how far the denoiser's output moves to the feature hints.

One weight moves the root's four features (rotation velocity, the two velocities in the body's
heading frame, height) together towards the hint's, one a keyframe's joints. Moving the root's
rotation and velocities together keeps the path they integrate to: copying either alone halfway
from an exact hint doubled the probe's pelvis error (docs/training.md).
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import torch
from torch import nn

#: The gate's view of the noise level s in [0, 1]: enough for a linear gate to open at high noise only.
NOISE_CODES = (lambda s: s, lambda s: s * s, lambda s: torch.relu(s - 0.5))

#: Width of the hidden layer of a gate that reads the hint alone (``ControlConfig.gate_reads``).
HINT_GATE_HIDDEN = 64


class HintGate(nn.Module):
    """Per frame, weights in [0, 1] from the hint's masks and flags, the noise level and
    (``reads="hidden"``) the copy's last hidden state; the denoiser's output moves that far
    towards the hint where the hint is given. ``root_extent`` (``ControlConfig.root_gate``) says
    where the root hint counts as given: on every frame of a motion with a trajectory
    (``"path"``), or up to its last given point (``"between"``). ``reads="hint"``: a small MLP
    over the masks, flags and noise level only, so that how far it opens cannot depend on what
    the motion is."""

    def __init__(self, n_joints: int, hidden_dim: int, root_extent: str = "path", reads: str = "hidden") -> None:
        super().__init__()
        from ikmo.control_hints import hint_dim

        self.n_joints = n_joints
        self.root_extent = "path_given" if root_extent == "path" else "inside"
        self.reads_hidden = reads == "hidden"
        inputs = hint_dim(n_joints) - 4 - 3 * (n_joints - 1) + len(NOISE_CODES)  # per-joint mask, flags, noise codes
        if self.reads_hidden:
            self.features: nn.Module = nn.Identity()
            self.linear = nn.Linear(inputs + hidden_dim, 2)
        else:
            self.features = nn.Sequential(nn.Linear(inputs, HINT_GATE_HIDDEN), nn.SiLU())
            self.linear = nn.Linear(HINT_GATE_HIDDEN, 2)
        nn.init.zeros_(self.linear.weight)
        nn.init.zeros_(self.linear.bias)

    def forward(self, hint: torch.Tensor, hidden: torch.Tensor, noise_level: torch.Tensor) -> Callable[[torch.Tensor], torch.Tensor]:
        """``noise_level [B]``: the step over the schedule's length (0 clean, 1 pure noise): how much
        the hint is worth against the model's own prediction depends on it most."""
        from ikmo.control_hints import hint_parts

        parts = hint_parts(hint, self.n_joints)
        codes = torch.stack([f(noise_level.to(hint.dtype)) for f in NOISE_CODES], dim=-1)[:, None].expand(-1, hint.shape[1], -1)
        read = [parts["joint_mask"], parts["flags"], codes] + ([hidden] if self.reads_hidden else [])
        # Clamped to [0, 1] going forward (exactly 0 at the zero start), straight through going
        # back: a plain clamp has no gradient at its bounds, and the gate starts on one.
        raw = self.linear(self.features(torch.cat(read, dim=-1)))
        gate = raw + (raw.clamp(0.0, 1.0) - raw).detach()
        root_w = gate[..., :1] * parts[self.root_extent]
        ric_w = gate[..., 1:] * parts["joint_mask"].repeat_interleave(3, dim=-1)
        return functools.partial(blend_towards_hint, root=parts["root"], ric=parts["ric"], root_w=root_w, ric_w=ric_w)


def blend_towards_hint(
    out: torch.Tensor, *, root: torch.Tensor, ric: torch.Tensor, root_w: torch.Tensor, ric_w: torch.Tensor
) -> torch.Tensor:
    """The denoiser's output with its root and ric features moved by the gate's weights."""
    r = 4 + ric.shape[-1]
    moved_root = out[..., :4] + root_w * (root - out[..., :4])
    moved_ric = out[..., 4:r] + ric_w * (ric - out[..., 4:r])
    return torch.cat([moved_root, moved_ric, out[..., r:]], dim=-1)
