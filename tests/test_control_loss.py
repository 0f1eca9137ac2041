"""The control task's keyframe-kink term against a frame-by-frame reference."""

from __future__ import annotations

import numpy as np
import torch

from ikmo.eval.realism import KEYFRAME_WINDOW
from ikmo.train.control_loss import _keyframe_kink


def _reference(error: np.ndarray, keyframes: np.ndarray, frame_mask: np.ndarray) -> float:
    """Loops over motions, frames and joints: the mean squared second difference at every frame
    within KEYFRAME_WINDOW of a keyframe whose neighbours are real."""
    values = []
    batch, frames, joints = error.shape[:3]
    for b in range(batch):
        keys = np.flatnonzero(keyframes[b])
        for t in range(1, frames - 1):
            if not frame_mask[b, t - 1 : t + 2].all() or not any(abs(t - k) <= KEYFRAME_WINDOW for k in keys):
                continue
            for j in range(joints):
                kink = error[b, t + 1, j] - 2 * error[b, t, j] + error[b, t - 1, j]
                values.append(float(kink @ kink))
    return float(np.mean(values)) if values else 0.0


def test_the_keyframe_kink_matches_a_frame_by_frame_reference() -> None:
    rng = np.random.default_rng(3)
    error = rng.normal(size=(3, 20, 4, 3))
    keyframes = np.zeros((3, 20), dtype=bool)
    keyframes[0, [0, 9]] = True
    keyframes[1, 19] = True  # at the last frame: only the centres before it count
    frame_mask = np.ones((3, 20), dtype=bool)
    frame_mask[1, 15:] = False  # padding: the keyframe at 19 is not a real frame's neighbour
    frame_mask[2, 12:] = False  # no keyframes at all
    got = _keyframe_kink(torch.from_numpy(error), torch.from_numpy(keyframes), torch.from_numpy(frame_mask))
    assert abs(float(got) - _reference(error, keyframes, frame_mask)) < 1e-9


def test_an_error_that_does_not_jump_at_the_keyframe_costs_nothing() -> None:
    frames = torch.arange(12, dtype=torch.float64)
    keyframes = torch.zeros(1, 12, dtype=torch.bool)
    keyframes[0, 6] = True
    mask = torch.ones(1, 12, dtype=torch.bool)
    drift = torch.stack([0.1 + 0.02 * frames, 0.0 * frames, -0.05 + 0.0 * frames], -1)[None, :, None]  # linear in time
    assert float(_keyframe_kink(drift, keyframes, mask)) < 1e-20
    snapped = drift.clone()
    snapped[0, 6] = 0.0  # the keyframe put in place, its neighbours left where they were
    jump = drift[0, 6, 0]
    # centres 5, 6, 7 see the jump: ‖e‖² at 5 and 7, 4‖e‖² at 6; centres 4 and 8 see nothing
    expected = float(6 * jump @ jump) / 5
    assert abs(float(_keyframe_kink(snapped, keyframes, mask)) - expected) < 1e-12
