"""MDM-style denoiser: a transformer encoder that predicts the clean motion x0.

Sequence: one conditioning token (timestep embedding + projected text embedding) followed
by the T motion frames, with a key-padding mask for frames past each motion's length.
ControlNet residuals, one per layer, are added after the matching encoder layer.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from ikmo.model.config import ModelConfig


class PositionalEncoding(nn.Module):
    """Fixed sinusoidal positions (sequence first dim = batch)."""

    def __init__(self, dim: int, max_len: int = 5000) -> None:
        super().__init__()
        pos = torch.arange(max_len).unsqueeze(1)
        div = torch.exp(torch.arange(0, dim, 2) * (-math.log(10000.0) / dim))
        pe = torch.zeros(max_len, dim)
        pe[:, 0::2] = torch.sin(pos * div)
        pe[:, 1::2] = torch.cos(pos * div)
        self.register_buffer("pe", pe, persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.pe[: x.shape[1]].unsqueeze(0)


class TimestepEmbedding(nn.Module):
    """Diffusion step → vector: sinusoidal code, then a small MLP (as MDM)."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.dim = dim
        self.mlp = nn.Sequential(nn.Linear(dim, dim), nn.SiLU(), nn.Linear(dim, dim))

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=t.device) / half)
        args = t.float()[:, None] * freqs[None]
        code = torch.cat([torch.sin(args), torch.cos(args)], dim=-1)
        return self.mlp(code)


def make_encoder(cfg: ModelConfig) -> nn.ModuleList:
    """The stack of transformer layers (kept as a list so residuals can enter between layers)."""
    layers = nn.ModuleList(
        nn.TransformerEncoderLayer(
            d_model=cfg.latent_dim,
            nhead=cfg.heads,
            dim_feedforward=cfg.ff_dim,
            dropout=cfg.dropout,
            activation="gelu",
            batch_first=True,
        )
        for _ in range(cfg.layers)
    )
    for layer in layers:
        layer.self_attn.dropout = cfg.attention_dropout
    return layers


def condition_token(
    time_embed: TimestepEmbedding, text_proj: nn.Linear, t: torch.Tensor, text: torch.Tensor, text_keep: torch.Tensor | None
) -> torch.Tensor:
    """``[B, 1, d]``: timestep + projected text, the text zeroed where ``text_keep`` is False (CFG)."""
    text_emb = text_proj(text)
    if text_keep is not None:
        text_emb = text_emb * text_keep[:, None].to(text_emb.dtype)
    return (time_embed(t) + text_emb).unsqueeze(1)


def key_padding(frame_mask: torch.Tensor) -> torch.Tensor | None:
    """Padding mask of the sequence ``[condition token, frames]`` (True = ignored); None when
    no frame is padded (the sampler's one motion at a time): the attention then takes its
    unmasked kernel, twice as fast on a CPU as the masked one for the same numbers (to 1e-6)."""
    if bool(frame_mask.all()):
        return None
    b = frame_mask.shape[0]
    return torch.cat([torch.zeros(b, 1, dtype=torch.bool, device=frame_mask.device), ~frame_mask], dim=1)


class MotionDenoiser(nn.Module):
    """Predicts x0 from a noisy motion ``x_t [B, T, D]``, the step ``t [B]`` and text embeddings."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        d = cfg.latent_dim
        self.input_proj = nn.Linear(cfg.feature_dim, d)
        self.time_embed = TimestepEmbedding(d)
        self.text_proj = nn.Linear(cfg.text_dim, d)
        self.positions = PositionalEncoding(d, cfg.max_frames + 1)
        self.layers = make_encoder(cfg)
        self.output_proj = nn.Linear(d, cfg.feature_dim)

    def forward(
        self,
        x_t: torch.Tensor,
        t: torch.Tensor,
        text: torch.Tensor,
        frame_mask: torch.Tensor,
        *,
        text_keep: torch.Tensor | None = None,
        residuals: list | None = None,
    ) -> torch.Tensor:
        """``x_t [B, T, D]``, ``t [B]``, ``text [B, text_dim]``, ``frame_mask [B, T]`` (True = real
        frame) → x0 ``[B, T, D]``. ``residuals``: one ``[B, T+1, d]`` tensor per layer, then
        optionally an output stage: a ``[B, T, D]`` correction added to the output, or a function
        of the output (a ControlNet's output skip and gate)."""
        frames = x_t.shape[1]
        if frames > self.cfg.max_frames:
            raise ValueError(f"x_t: {frames} frames exceed the model's max_frames {self.cfg.max_frames}")
        n = len(self.layers)
        if residuals is not None and len(residuals) not in (n, n + 1):
            raise ValueError(f"residuals: expected {n} (or {n + 1} with an output correction), got {len(residuals)}")
        h = self.input_proj(x_t)  # (B, T, d)
        h = torch.cat([condition_token(self.time_embed, self.text_proj, t, text, text_keep), h], dim=1)  # (B, T+1, d)
        h = self.positions(h)
        pad = key_padding(frame_mask)
        for i, layer in enumerate(self.layers):
            h = layer(h, src_key_padding_mask=pad)
            if residuals is not None:
                h = h + residuals[i]
        out = self.output_proj(h[:, 1:])
        if residuals is not None and len(residuals) == n + 1:
            stage = residuals[n]
            out = stage(out) if callable(stage) else out + stage
        return out
