"""The networks: shapes and masks, zero-initialised ControlNet, classifier-free guidance."""

from __future__ import annotations

from dataclasses import replace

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


VARIANTS = {
    "dual": ControlConfig(),
    "single": ControlConfig(mode="single"),
    "hint": ControlConfig(feature_hint=True, encoder_init="default"),
    "skip": ControlConfig(feature_hint=True, output_skip=True, encoder_init="default"),
    "gate": ControlConfig(feature_hint=True, output_gate=True, encoder_init="default"),
    "gate-between": ControlConfig(feature_hint=True, output_gate=True, encoder_init="default", root_gate="between"),
    "gate-hint": ControlConfig(feature_hint=True, output_gate=True, encoder_init="default", root_gate="between", gate_reads="hint"),
}


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_fresh_controlnet_leaves_the_base_unchanged(tiny, variant: str) -> None:
    cfg = VARIANTS[variant]
    net = MotionControlNet.from_denoiser(tiny, cfg, 22).eval()
    x, t, text, mask = _batch()
    joints = torch.randn(3, 20, 22, 3)
    controls = sample_training_controls(joints, mask.sum(1), ControlConfig(), torch.Generator().manual_seed(0))
    inputs = encoder_inputs(controls, HUMANML3D, cfg, (torch.zeros(263), torch.ones(263)))
    residuals = net(x, t, text, mask, inputs)
    staged = cfg.output_skip or cfg.output_gate
    assert len(residuals) == len(tiny.layers) + staged  # the output stage comes last
    assert all(r.abs().max() == 0 for r in residuals[: len(tiny.layers)])
    assert torch.equal(tiny(x, t, text, mask, residuals=residuals), tiny(x, t, text, mask))
    if staged:  # ... and it acts on the output, not on a layer
        residuals[-1] = torch.ones_like(x)
        torch.testing.assert_close(tiny(x, t, text, mask, residuals=residuals), tiny(x, t, text, mask) + 1)


def _through_open_gate(tiny, cfg: ControlConfig, controls: Controls) -> tuple[torch.Tensor, torch.Tensor, dict]:
    """The denoiser's output with a fully opened gate, its output alone, and the hint's parts."""
    from ikmo.control_hints import hint_parts

    net = MotionControlNet.from_denoiser(tiny, cfg, 22).eval()
    with torch.no_grad():
        net.gate.linear.bias.fill_(5.0)  # clamped to 1
    x, t, text, mask = _batch(controls.batch)
    inputs = encoder_inputs(controls, HUMANML3D, cfg, (torch.zeros(263), torch.ones(263)))
    out = tiny(x, t, text, mask, residuals=net(x, t, text, mask, inputs))
    return out, tiny(x, t, text, mask), hint_parts(inputs["feature_hint"], 22)


def test_the_output_gate_moves_the_root_features_together_to_the_hint(tiny) -> None:
    """Opened fully, the gate puts the root's four features (and a keyframe's ric) at the hint's:
    the pelvis then walks the given path exactly, whatever the denoiser predicted."""
    joints = torch.randn(2, 20, 22, 3)
    traj_mask = torch.ones(2, 20, dtype=torch.bool)
    traj_mask[1] = False  # no trajectory: the root stays the model's
    keys = torch.zeros(2, 20, dtype=torch.bool)
    keys[0, 5] = True
    controls = Controls(joints[:, :, 0] * traj_mask[..., None], traj_mask, joints * keys[..., None, None], keys)
    out, plain, hint = _through_open_gate(tiny, VARIANTS["gate"], controls)
    torch.testing.assert_close(out[0, :, :4], hint["root"][0])
    torch.testing.assert_close(out[1, :, :4], plain[1, :, :4])
    torch.testing.assert_close(out[0, 5, 4:67], hint["ric"][0, 5])
    torch.testing.assert_close(out[0, 6, 4:67], plain[0, 6, 4:67])
    torch.testing.assert_close(out[..., 67:], plain[..., 67:])


def test_the_between_gate_leaves_the_root_after_the_last_point_to_the_model(tiny) -> None:
    """With ``root_gate="between"`` a fully open gate walks the path up to the last given point
    and moves nothing after it, where the hint only stands still."""
    joints = torch.randn(1, 20, 22, 3)
    traj_mask = torch.zeros(1, 20, dtype=torch.bool)
    traj_mask[0, [4, 12]] = True
    controls = Controls(joints[:, :, 0] * traj_mask[..., None], traj_mask, torch.zeros_like(joints), torch.zeros(1, 20, dtype=torch.bool))
    out, plain, hint = _through_open_gate(tiny, VARIANTS["gate-between"], controls)
    torch.testing.assert_close(out[0, :13, :4], hint["root"][0, :13])
    torch.testing.assert_close(out[0, 13:, :4], plain[0, 13:, :4])
    with pytest.raises(ValueError, match="root_gate"):
        ControlConfig(feature_hint=True, output_gate=True, root_gate="everywhere")


def test_a_gate_that_reads_the_hint_opens_alike_for_any_motion(tiny) -> None:
    """``gate_reads="hint"``: how far the gate opens depends on the hint and the noise level, not on
    the motion being denoised (a hidden-state gate opened half as far on unseen sources); a
    hidden-state gate trained the same way does depend on it."""
    torch.manual_seed(0)
    joints = torch.randn(1, 20, 22, 3)
    traj_mask = torch.zeros(1, 20, dtype=torch.bool)
    traj_mask[0, [0, 6, 15]] = True
    controls = Controls(joints[:, :, 0] * traj_mask[..., None], traj_mask, torch.zeros_like(joints), torch.zeros(1, 20, dtype=torch.bool))
    x, t, text, mask = _batch(1)
    other = torch.randn_like(x) * 3
    weights = {}
    for reads in ("hint", "hidden"):
        cfg = replace(VARIANTS["gate-hint"], gate_reads=reads)
        net = MotionControlNet.from_denoiser(tiny, cfg, 22).eval()
        with torch.no_grad():  # a trained gate: nothing of it zero
            for p in net.gate.parameters():
                p.normal_(0.0, 0.3)
        inputs = encoder_inputs(controls, HUMANML3D, cfg, (torch.zeros(263), torch.ones(263)))
        seen = []
        hook = net.gate.linear.register_forward_hook(lambda _m, _i, out, seen=seen: seen.append(out))
        for motion in (x, other):
            net(motion, t, text, mask, inputs)
        hook.remove()
        weights[reads] = seen
    torch.testing.assert_close(weights["hint"][0], weights["hint"][1])
    assert not torch.allclose(weights["hidden"][0], weights["hidden"][1])
    with pytest.raises(ValueError, match="gate_reads"):
        ControlConfig(feature_hint=True, output_gate=True, gate_reads="text")


def test_feature_hints_need_the_stats_and_the_dual_mode() -> None:
    controls = Controls.empty(1, 10)
    with pytest.raises(ValueError, match="stats"):
        encoder_inputs(controls, HUMANML3D, ControlConfig(feature_hint=True))
    with pytest.raises(ValueError, match="need feature_hint"):
        ControlConfig(output_skip=True)
    with pytest.raises(ValueError, match="need feature_hint"):
        ControlConfig(output_gate=True)
    with pytest.raises(ValueError, match="dual"):
        ControlConfig(mode="single", feature_hint=True)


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


def test_a_closed_gate_still_learns(tiny) -> None:
    """The gate starts at exactly 0 (a fresh ControlNet changes nothing) and still gets a gradient
    there: a plain clamp has none at its bounds, and a gate that never moved was found so."""
    cfg = VARIANTS["gate"]
    net = MotionControlNet.from_denoiser(tiny, cfg, 22)
    x, t, text, mask = _batch(2)
    joints = torch.randn(2, 20, 22, 3)
    controls = Controls(joints[:, :, 0], torch.ones(2, 20, dtype=torch.bool), joints, torch.ones(2, 20, dtype=torch.bool))
    inputs = encoder_inputs(controls, HUMANML3D, cfg, (torch.zeros(263), torch.ones(263)))
    out = tiny(x, t, text, mask, residuals=net(x, t, text, mask, inputs))
    ((out - x) ** 2).mean().backward()
    assert float(net.gate.linear.weight.grad.abs().sum()) > 0
