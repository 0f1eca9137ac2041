"""Root drift augmentation: the drifted clip is the same movement on another path."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from ikmo import kinematics
from ikmo.train.config import ConfigError, TrainConfig
from ikmo.train.drift import DRIFT_SPEED, MAX_DRIFT_TURN, drift_roots


def _clips(b: int = 64, t: int = 60) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Normalised features of clips walking straight ahead at 1 m/s (20 fps), real-scale stats."""
    mean, std = torch.zeros(263), torch.ones(263)
    std[:4] = torch.tensor([0.02, 0.02, 0.03, 0.1])
    mean[:4] = torch.tensor([0.0, 0.0, 0.04, 0.9])
    raw = torch.zeros(b, t, 263)
    raw[..., 2] = 0.05  # forward, in the body's frame
    raw[..., 3] = 0.9
    raw[..., 4:67] = torch.randn(21 * 3) * 0.3
    lengths = torch.randint(20, t + 1, (b,), generator=torch.Generator().manual_seed(3))
    return (raw - mean) / std, lengths, mean, std


def test_drift_bends_the_path_and_keeps_the_movement() -> None:
    x0, lengths, mean, std = _clips()
    out = drift_roots(x0, lengths, mean, std, 0.5, torch.Generator().manual_seed(0))
    changed = (out != x0).any(-1).any(-1)
    assert 16 < int(changed.sum()) < 48  # about half of 64
    torch.testing.assert_close(out[..., 3:], x0[..., 3:])  # height, poses, the rest: untouched
    raw = (out * std + mean).numpy()
    for i in np.flatnonzero(changed.numpy()):
        n = int(lengths[i])
        # The heading (half-angle) turns by a constant per frame, at most MAX_DRIFT_TURN over the clip.
        extra = raw[i, :n, 0]
        assert np.allclose(extra, extra[0], atol=1e-6) and abs(extra.sum() * 2) <= MAX_DRIFT_TURN + 1e-5
        speed = raw[i, :n, 2] / 0.05
        assert np.allclose(speed, speed[0], atol=1e-5) and DRIFT_SPEED[0] <= speed[0] <= DRIFT_SPEED[1]
        # Recovered, the clip walks an arc: as far along it as the speed says, turned by the drift.
        pelvis = kinematics.recover_from_ric(torch.from_numpy(raw[i : i + 1, :n]), "humanml3d")[0, :, 0].numpy()
        steps = np.linalg.norm(np.diff(pelvis[:, [0, 2]], axis=0), axis=-1)
        assert np.allclose(steps, 0.05 * speed[0], atol=1e-4)
        heading = np.arctan2(*np.diff(pelvis[-2:, [0, 2]], axis=0)[0])
        assert abs(abs(heading) - abs(extra[0] * 2 * (n - 1))) < 1e-3  # the last step's heading: frames 0..n-2 turned


def test_no_share_no_change_and_only_the_control_task() -> None:
    x0, lengths, mean, std = _clips(8)
    assert drift_roots(x0, lengths, mean, std, 0.0, torch.Generator().manual_seed(0)) is x0
    with pytest.raises(ConfigError, match="drift_augment"):
        TrainConfig(task="base", data="d", out="o", drift_augment=0.5)
    with pytest.raises(ConfigError, match="share"):
        TrainConfig(task="control", data="d", out="o", base="b", drift_augment=1.5)
    assert math.isclose(MAX_DRIFT_TURN, math.pi / 2)
