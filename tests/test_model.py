"""The networks: shapes and masks, zero-initialised ControlNet, classifier-free guidance."""

from __future__ import annotations

import pytest
import torch

from ikmo.control import Controls, encoder_inputs, frames_for_level, sample_training_controls
from ikmo.model import PRESETS, ControlConfig, MotionControlNet, MotionDenoiser
from ikmo.skeleton import HUMANML3D


@pytest.fixture
def tiny() -> MotionDenoiser:
    torch.manual_seed(0)
    return MotionDenoiser(PRESETS["tiny"]).eval()


def _batch(b: int = 3, t: int = 20):
    g = torch.Generator().manual_seed(1)
    x = torch.randn(b, t, 263, generator=g)
    steps = torch.randint(0, 1000, (b,), generator=g)
    text = torch.randn(b, 384, generator=g)
    mask = torch.arange(t)[None] < torch.tensor([t, t - 5, 7])[:b, None]
    return x, steps, text, mask


def test_denoiser_shapes(tiny) -> None:
    x, t, text, mask = _batch()
    assert tiny(x, t, text, mask).shape == x.shape


def test_padding_does_not_leak_into_real_frames(tiny) -> None:
    x, t, text, mask = _batch()
    out = tiny(x, t, text, mask)
    x2 = x.clone()
    x2[~mask] = 100.0  # garbage in padded frames
    out2 = tiny(x2, t, text, mask)
    assert torch.allclose(out[mask], out2[mask], atol=1e-5)


def test_text_drop_is_the_unconditional_model(tiny) -> None:
    x, t, text, mask = _batch()
    keep = torch.zeros(3, dtype=torch.bool)
    a = tiny(x, t, text, mask, text_keep=keep)
    b = tiny(x, t, torch.randn_like(text), mask, text_keep=keep)
    assert torch.allclose(a, b, atol=1e-6)
    assert not torch.allclose(a, tiny(x, t, text, mask), atol=1e-4)


def test_too_many_frames_is_an_error(tiny) -> None:
    x = torch.zeros(1, 197, 263)
    with pytest.raises(ValueError, match="max_frames"):
        tiny(x, torch.zeros(1, dtype=torch.long), torch.zeros(1, 384), torch.ones(1, 197, dtype=torch.bool))


@pytest.mark.parametrize("mode", ["dual", "single"])
def test_fresh_controlnet_leaves_the_base_unchanged(tiny, mode: str) -> None:
    net = MotionControlNet.from_denoiser(tiny, ControlConfig(mode=mode), 22).eval()
    x, t, text, mask = _batch()
    joints = torch.randn(3, 20, 22, 3)
    controls = sample_training_controls(joints, mask.sum(1), ControlConfig(), torch.Generator().manual_seed(0))
    inputs = encoder_inputs(controls, HUMANML3D, ControlConfig(mode=mode))
    residuals = net(x, t, text, mask, inputs)
    assert len(residuals) == len(tiny.layers)
    assert all(r.abs().max() == 0 for r in residuals)
    assert torch.equal(tiny(x, t, text, mask, residuals=residuals), tiny(x, t, text, mask))


def test_controlnet_copies_the_base_weights(tiny) -> None:
    net = MotionControlNet.from_denoiser(tiny, ControlConfig(), 22)
    for a, b in zip(net.layers.parameters(), tiny.layers.parameters(), strict=True):
        assert torch.equal(a, b)
        assert a.data_ptr() != b.data_ptr()  # a trainable copy, not shared storage


def test_sparsity_levels() -> None:
    assert frames_for_level("1", 196) == 1
    assert frames_for_level("5", 196) == 5
    assert frames_for_level("25%", 196) == 49
    assert frames_for_level("100%", 196) == 196
    assert frames_for_level("5", 3) == 3
    with pytest.raises(ValueError, match="sparsity"):
        frames_for_level("lots", 10)


def test_training_controls_respect_lengths_and_levels() -> None:
    joints = torch.randn(64, 30, 22, 3)
    lengths = torch.randint(5, 31, (64,))
    cfg = ControlConfig(pose_rotation_deg=0)
    c = sample_training_controls(joints, lengths, cfg, torch.Generator().manual_seed(3))
    frames = torch.arange(30)[None]
    assert not (c.traj_mask & (frames >= lengths[:, None])).any()
    assert not (c.pose_mask & (frames >= lengths[:, None])).any()
    counts = set(c.traj_mask.sum(1).tolist()) | set(c.pose_mask.sum(1).tolist())
    assert {1, 2, 5} <= counts  # several levels drawn
    assert torch.equal(c.traj[c.traj_mask], joints[:, :, 0][c.traj_mask])
    assert torch.equal(c.poses[c.pose_mask], joints[c.pose_mask])


def test_pose_rotations_keep_the_pelvis_and_bone_lengths() -> None:
    joints = torch.randn(4, 10, 22, 3)
    c = sample_training_controls(joints, torch.full((4,), 10), ControlConfig(pose_rotation_deg=15), torch.Generator().manual_seed(4))
    p, j = c.poses[c.pose_mask], joints[c.pose_mask]
    assert torch.allclose(p[:, 0], j[:, 0], atol=1e-6)
    assert torch.allclose((p - p[:, :1]).norm(dim=-1), (j - j[:, :1]).norm(dim=-1), atol=1e-5)
    assert not torch.allclose(p, j)


def test_encoder_inputs_are_zero_off_the_controlled_frames() -> None:
    joints = torch.randn(2, 12, 22, 3)
    c = sample_training_controls(joints, torch.full((2,), 12), ControlConfig(), torch.Generator().manual_seed(5))
    dual = encoder_inputs(c, HUMANML3D, ControlConfig())
    assert dual["traj_input"].shape == (2, 12, 4)
    assert dual["pose_input"].shape == (2, 12, 67)
    assert torch.all(dual["traj_input"][~c.traj_mask] == 0)
    assert torch.all(dual["pose_input"][~c.pose_mask] == 0)
    single = encoder_inputs(c, HUMANML3D, ControlConfig(mode="single"))["hint_input"]
    assert single.shape == (2, 12, 88)


def test_controls_validate_shapes_and_values() -> None:
    with pytest.raises(ValueError, match="poses"):
        Controls(torch.zeros(1, 5, 3), torch.zeros(1, 5), torch.zeros(1, 5, 21, 2), torch.zeros(1, 5))
    bad = torch.zeros(1, 5, 3)
    bad[0, 2, 0] = float("nan")
    mask = torch.zeros(1, 5, dtype=torch.bool)
    mask[0, 2] = True
    with pytest.raises(ValueError, match="NaN"):
        Controls(bad, mask, torch.zeros(1, 5, 22, 3), torch.zeros(1, 5))
