"""The text-to-motion evaluator's networks (Guo et al., CVPR 2022), written from the paper's
architecture so the original ``finest.tar`` weights load into them unchanged.

* :class:`MovementConvEncoder`: two stride-2 convolutions turn features (foot contacts
  dropped) into one "movement" latent per 4 frames; trained first as an autoencoder with
  :class:`MovementConvDecoder`, then frozen.
* :class:`MotionEncoderBiGRU`: a bidirectional GRU over the movement latents → co-embedding.
* :class:`TextEncoderBiGRU`: word vectors + POS one-hots → bidirectional GRU → co-embedding.

Parameter names follow the original modules (``main``, ``out_net``, ``input_emb``, ``gru``,
``output_net``, ``hidden``), which keeps the key map of :func:`ikmo.eval.evaluator.load_t2m`
a checked identity.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn.utils.rnn import pack_padded_sequence


def _init(module: nn.Module) -> None:
    """Xavier-normal weights and zero biases for linear and convolution layers."""
    if isinstance(module, (nn.Linear, nn.Conv1d, nn.ConvTranspose1d)):
        nn.init.xavier_normal_(module.weight)
        if module.bias is not None:
            nn.init.zeros_(module.bias)


class MovementConvEncoder(nn.Module):
    """Features ``[B, T, D-4]`` → movement latents ``[B, T/4, latent]``."""

    def __init__(self, input_size: int, hidden_size: int, output_size: int, dropout: float = 0.2) -> None:
        super().__init__()
        self.main = nn.Sequential(
            nn.Conv1d(input_size, hidden_size, 4, 2, 1),
            nn.Dropout(dropout),
            nn.LeakyReLU(0.2),
            nn.Conv1d(hidden_size, output_size, 4, 2, 1),
            nn.Dropout(dropout),
            nn.LeakyReLU(0.2),
        )
        self.out_net = nn.Linear(output_size, output_size)
        self.apply(_init)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.main(x.permute(0, 2, 1)).permute(0, 2, 1)  # (B, T/4, latent)
        return self.out_net(h)


class MovementConvDecoder(nn.Module):
    """Movement latents ``[B, T/4, latent]`` → features ``[B, T, D-4]`` (pre-training only)."""

    def __init__(self, input_size: int, hidden_size: int, output_size: int) -> None:
        super().__init__()
        self.main = nn.Sequential(
            nn.ConvTranspose1d(input_size, hidden_size, 4, 2, 1),
            nn.LeakyReLU(0.2),
            nn.ConvTranspose1d(hidden_size, output_size, 4, 2, 1),
            nn.LeakyReLU(0.2),
        )
        self.out_net = nn.Linear(output_size, output_size)
        self.apply(_init)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        h = self.main(z.permute(0, 2, 1)).permute(0, 2, 1)  # (B, T, D-4)
        return self.out_net(h)


class _BiGRUHead(nn.Module):
    """A bidirectional GRU whose two final states go through an MLP head."""

    def __init__(self, input_size: int, hidden_size: int, output_size: int) -> None:
        super().__init__()
        self.hidden_size = hidden_size
        self.input_emb = nn.Linear(input_size, hidden_size)
        self.gru = nn.GRU(hidden_size, hidden_size, batch_first=True, bidirectional=True)
        self.output_net = nn.Sequential(
            nn.Linear(hidden_size * 2, hidden_size),
            nn.LayerNorm(hidden_size),
            nn.LeakyReLU(0.2),
            nn.Linear(hidden_size, output_size),
        )
        self.hidden = nn.Parameter(torch.randn(2, 1, hidden_size))  # learned initial state
        self.input_emb.apply(_init)
        self.output_net.apply(_init)

    def encode(self, x: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        b = x.shape[0]
        emb = self.input_emb(x)
        h0 = self.hidden.repeat(1, b, 1)  # (2, B, H)
        packed = pack_padded_sequence(emb, lengths.cpu().clamp(min=1), batch_first=True, enforce_sorted=False)
        _, last = self.gru(packed, h0)  # last: (2, B, H), in the caller's batch order
        return self.output_net(torch.cat([last[0], last[1]], dim=-1))


class MotionEncoderBiGRU(_BiGRUHead):
    """Movement latents ``[B, T/4, latent]`` and their lengths (in latents) → ``[B, coemb]``."""

    def forward(self, movements: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        return self.encode(movements, lengths)


class TextEncoderBiGRU(_BiGRUHead):
    """Word vectors ``[B, L, word]`` + POS one-hots ``[B, L, pos]`` → ``[B, coemb]``."""

    def __init__(self, word_size: int, pos_size: int, hidden_size: int, output_size: int) -> None:
        super().__init__(word_size, hidden_size, output_size)
        self.pos_emb = nn.Linear(pos_size, word_size)
        self.pos_emb.apply(_init)

    def forward(self, word_embs: torch.Tensor, pos_onehot: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        return self.encode(word_embs + self.pos_emb(pos_onehot), lengths)
