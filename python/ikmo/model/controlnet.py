"""Motion ControlNet: a trainable copy of the denoiser's encoder fed by control encoders.

Dual mode (IKMo): a Trajectory Encoder (pelvis xyz + validity, per frame) and a Pose Encoder
(22 root-relative joints + validity, per frame) run in parallel; their features are fused
and added to the embedded noisy motion entering the copied encoder. Each copied layer's
output goes through a zero-initialised linear layer and is added to the matching base
layer, so a fresh ControlNet leaves the base model's output unchanged.

With ``feature_hint`` a third encoder reads the controls as the features they decide, and
with ``output_skip`` a zero-initialised head also corrects the denoiser's output directly
(``ControlConfig``).

Single mode (the OmniControl-style baseline): one hint encoder over the global positions of
the pelvis and the keyframe joints.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import torch
from torch import nn

from ikmo.model.config import ControlConfig, ModelConfig
from ikmo.model.denoiser import MotionDenoiser, condition_token, key_padding
from ikmo.model.gate import HintGate

# The denoiser parts the ControlNet copies (its trainable copy of the encoder).
COPIED = ("input_proj", "time_embed", "text_proj", "layers")


def zero_linear(dim: int) -> nn.Linear:
    layer = nn.Linear(dim, dim)
    nn.init.zeros_(layer.weight)
    nn.init.zeros_(layer.bias)
    return layer


class FrameEncoder(nn.Module):
    """Per-frame MLP over ``[B, T, in_dim]`` controls; with ``zero_init`` its last layer starts
    at zero so the untrained encoder adds nothing."""

    def __init__(self, in_dim: int, hidden: int, out_dim: int, zero_init: bool = True) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(in_dim, hidden), nn.SiLU(), nn.Linear(hidden, hidden), nn.SiLU())
        self.out = nn.Linear(hidden, out_dim)
        if zero_init:
            nn.init.zeros_(self.out.weight)
            nn.init.zeros_(self.out.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(self.net(x))


class SkipHead(nn.Module):
    """The output skip: a per-frame correction ``[B, T, D]`` from the feature hints and the copy's
    last hidden state. A linear map of the hints (a hint already is the feature it names, so
    the map it needs is close to a selection) plus an MLP of both; each starts at zero."""

    def __init__(self, hint_dim: int, hidden_dim: int, mlp_hidden: int, out_dim: int) -> None:
        super().__init__()
        self.linear = nn.Linear(hint_dim, out_dim)
        nn.init.zeros_(self.linear.weight)
        nn.init.zeros_(self.linear.bias)
        self.mlp = FrameEncoder(hint_dim + hidden_dim, mlp_hidden, out_dim, zero_init=True)

    def forward(self, hint: torch.Tensor, hidden: torch.Tensor) -> torch.Tensor:
        return self.linear(hint) + self.mlp(torch.cat([hint, hidden], dim=-1))


class MotionControlNet(nn.Module):
    """Produces per-layer residuals for a :class:`MotionDenoiser` from control signals."""

    def __init__(self, model_cfg: ModelConfig, control_cfg: ControlConfig, n_joints: int) -> None:
        super().__init__()
        self.model_cfg = model_cfg
        self.cfg = control_cfg
        self.n_joints = n_joints
        d = model_cfg.latent_dim
        h = control_cfg.encoder_hidden
        zero = control_cfg.encoder_init == "zero"
        if control_cfg.mode == "dual":
            # xyz + valid (+ the path's velocity and the distance to the nearest point)
            self.traj_encoder = FrameEncoder(8 if control_cfg.traj_velocity else 4, h, d, zero)
            self.pose_encoder = FrameEncoder(3 * n_joints + 1, h, d, zero)  # root-relative joints + valid
            self.fuse = nn.Linear(2 * d, d) if control_cfg.fusion == "concat" else None
            if control_cfg.feature_hint:
                from ikmo.control_hints import hint_dim

                self.feature_encoder = FrameEncoder(hint_dim(n_joints), h, d, zero)
                if control_cfg.output_skip:
                    self.skip = SkipHead(hint_dim(n_joints), d, h, model_cfg.feature_dim)
                if control_cfg.output_gate:
                    self.gate = HintGate(n_joints, d, control_cfg.root_gate, control_cfg.gate_reads)
        else:
            self.hint_encoder = FrameEncoder(4 * n_joints, h, d, zero)  # global xyz + valid per joint
        # The trainable copy (filled by `from_denoiser`; random init otherwise).
        base = MotionDenoiser(model_cfg)
        self.input_proj = base.input_proj
        self.time_embed = base.time_embed
        self.text_proj = base.text_proj
        self.positions = base.positions
        self.layers = base.layers
        self.zero_out = nn.ModuleList(zero_linear(d) for _ in range(model_cfg.layers))

    @classmethod
    def from_denoiser(cls, base: MotionDenoiser, control_cfg: ControlConfig, n_joints: int) -> MotionControlNet:
        """A ControlNet whose copied parts start from ``base``'s weights."""
        net = cls(base.cfg, control_cfg, n_joints)
        for name in COPIED:
            # A deep copy keeps requires_grad: a frozen base would give a frozen "trainable" copy.
            setattr(net, name, copy.deepcopy(getattr(base, name)).requires_grad_(control_cfg.train_copy))
        return net

    def encode_controls(self, controls: dict[str, torch.Tensor]) -> torch.Tensor:
        """``[B, T, d]`` control features from the encoder inputs prepared by ``ikmo.control``."""
        if self.cfg.mode == "dual":
            traj = self.traj_encoder(controls["traj_input"])
            pose = self.pose_encoder(controls["pose_input"])
            fused = self.fuse(torch.cat([traj, pose], dim=-1)) if self.fuse is not None else traj + pose
            if self.cfg.feature_hint:
                fused = fused + self.feature_encoder(controls["feature_hint"])
            return fused
        return self.hint_encoder(controls["hint_input"])

    def forward(
        self,
        x_t: torch.Tensor,
        t: torch.Tensor,
        text: torch.Tensor,
        frame_mask: torch.Tensor,
        controls: dict[str, torch.Tensor],
        *,
        text_keep: torch.Tensor | None = None,
    ) -> list:
        """One residual ``[B, T+1, d]`` per base layer; with ``output_skip`` or ``output_gate`` then
        the output stage, a function the denoiser applies to its output."""
        h = self.input_proj(x_t) + self.encode_controls(controls)  # (B, T, d)
        cond = condition_token(self.time_embed, self.text_proj, t, text, text_keep)
        h = self.positions(torch.cat([cond, h], dim=1))  # (B, T+1, d)
        pad = key_padding(frame_mask)
        out = []
        for layer, zero in zip(self.layers, self.zero_out, strict=True):
            h = layer(h, src_key_padding_mask=pad)
            out.append(zero(h))
        if self.cfg.output_skip or self.cfg.output_gate:
            out.append(self._output_stage(controls["feature_hint"], h[:, 1:], t))
        return out

    def _output_stage(self, hint: torch.Tensor, hidden: torch.Tensor, t: torch.Tensor) -> Callable[[torch.Tensor], torch.Tensor]:
        """What the denoiser applies to its output: the skip's correction added, then the gate's blend."""
        skip = self.skip(hint, hidden) if self.cfg.output_skip else None
        gate = self.gate(hint, hidden, t.float() / self.model_cfg.diffusion_steps) if self.cfg.output_gate else None

        def stage(out: torch.Tensor) -> torch.Tensor:
            if skip is not None:
                out = out + skip
            return gate(out) if gate is not None else out

        return stage
