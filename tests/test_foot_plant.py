"""Foot planting (the sampler's last stage): grounded feet stop sliding, the pelvis, the hips,
the keyframes and the rest of the body stay put, the legs keep their bone lengths, and the
features encode exactly the planted joints."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ikmo import kinematics
from ikmo.diffusion import FootPlantConfig, plant_feet
from ikmo.diffusion.foot_plant import grounded_transitions, leg_chains
from ikmo.kinematics import recover_from_ric
from ikmo.skeleton import HUMANML3D, get_skeleton
from tests.kin_fixtures import random_motion

LEFT_FOOT = [7, 10]


def sliding_features(frames: int = 60, slide: float = 0.3, seed: int = 0) -> torch.Tensor:
    """HumanML3D features ``[1, T, 263]`` of a motion on the floor whose left foot slides
    ``slide`` metres while its toe is grounded."""
    joints = random_motion(np.random.default_rng(seed), frames + 1, walk=0.0)
    joints[..., 1] -= joints[:, [10, 11], 1].min()  # toes on the floor
    joints[:, LEFT_FOOT, 1] = np.minimum(joints[:, LEFT_FOOT, 1], [[0.08, 0.02]])  # the left toe stays grounded
    joints[:, LEFT_FOOT, 0] += np.linspace(0, slide, frames + 1)[:, None]
    return torch.from_numpy(kinematics.features_from_joints(joints))[None]


def leg_lengths(joints: torch.Tensor) -> torch.Tensor:
    chains = leg_chains(HUMANML3D)
    return torch.stack([(joints[..., c[k + 1], :] - joints[..., c[k], :]).norm(dim=-1) for c in chains for k in range(len(c) - 1)], -1)


def grounded_drift(joints: torch.Tensor, toe: int = 10) -> torch.Tensor:
    """Horizontal toe steps over transitions where the toe is below 5 cm in both frames."""
    low = joints[0, :, toe, 1] < 0.05
    on = low[1:] & low[:-1]
    return (joints[0, 1:, toe][:, [0, 2]] - joints[0, :-1, toe][:, [0, 2]]).norm(dim=-1)[on]


def test_leg_chains_run_from_hip_to_toe() -> None:
    assert leg_chains(HUMANML3D) == [[1, 4, 7, 10], [2, 5, 8, 11]]
    kit = get_skeleton("kit")
    for chain, (ankle, toe) in zip(leg_chains(kit), (kit.feet_left, kit.feet_right), strict=True):
        assert chain[-1] == toe and ankle in chain and kit.parents[chain[0]] == 0


def test_a_sliding_grounded_foot_is_held_still_and_nothing_else_moves() -> None:
    x = sliding_features()
    mask = torch.ones(x.shape[:2], dtype=torch.bool)
    before = recover_from_ric(x)
    out = plant_feet(x, HUMANML3D, FootPlantConfig(), mask)
    after = recover_from_ric(out)
    assert grounded_drift(after).sum() < 0.2 * grounded_drift(before).sum()
    torch.testing.assert_close(after[..., 0, :], before[..., 0, :])  # the pelvis path: the controls
    legs = {j for c in leg_chains(HUMANML3D) for j in c[1:]}
    others = [j for j in range(22) if j not in legs]
    torch.testing.assert_close(after[:, :, others], before[:, :, others], atol=1e-5, rtol=0)
    # Only the root-relative positions change: velocities, rotations and contacts are the model's.
    ric = HUMANML3D.slices.ric
    torch.testing.assert_close(out[..., : ric.start], x[..., : ric.start])
    torch.testing.assert_close(out[..., ric.stop :], x[..., ric.stop :])
    # The legs keep their lengths to within a centimetre.
    assert (leg_lengths(after) - leg_lengths(before)).abs().max() < 0.01


def test_keyframes_and_padding_are_not_moved() -> None:
    x = sliding_features()
    mask = torch.ones(x.shape[:2], dtype=torch.bool)
    mask[:, 50:] = False  # padding
    fixed = torch.zeros_like(mask)
    fixed[:, [10, 30]] = True
    before = recover_from_ric(x)
    after = recover_from_ric(plant_feet(x, HUMANML3D, FootPlantConfig(), mask, fixed=fixed))
    for frames in ([10, 30], list(range(50, x.shape[1]))):
        torch.testing.assert_close(after[:, frames], before[:, frames], atol=1e-5, rtol=0)
    assert not torch.allclose(after[:, 20], before[:, 20], atol=1e-4)


def test_a_foot_left_behind_slides_instead_of_stretching_the_leg() -> None:
    x = sliding_features(slide=1.5)  # 1.5 m of slide: pinning it would need a 2 m leg
    mask = torch.ones(x.shape[:2], dtype=torch.bool)
    before = recover_from_ric(x)
    after = recover_from_ric(plant_feet(x, HUMANML3D, FootPlantConfig(), mask))
    assert (leg_lengths(after) - leg_lengths(before)).abs().max() < 0.05
    assert grounded_drift(after).sum() < grounded_drift(before).sum()


def test_nothing_grounded_or_zero_iterations_leaves_the_features_bit_identical() -> None:
    x = sliding_features()
    mask = torch.ones(x.shape[:2], dtype=torch.bool)
    assert torch.equal(plant_feet(x, HUMANML3D, FootPlantConfig(iters=0), mask), x)
    lifted = x.clone()
    lifted[..., 3] += 1.0  # the whole body a metre up (the root-relative positions keep absolute heights)
    lifted[..., HUMANML3D.slices.ric.start + 1 : HUMANML3D.slices.ric.stop : 3] += 1.0
    assert not grounded_transitions(recover_from_ric(lifted), HUMANML3D, FootPlantConfig(), lifted, mask).any()
    torch.testing.assert_close(plant_feet(lifted, HUMANML3D, FootPlantConfig(), mask), lifted, atol=1e-5, rtol=0)


def test_predicted_contacts_narrow_the_grounded_frames() -> None:
    x = sliding_features()
    mask = torch.ones(x.shape[:2], dtype=torch.bool)
    joints = recover_from_ric(x)
    by_height = grounded_transitions(joints, HUMANML3D, FootPlantConfig(), x, mask)
    no_contact = x.clone()
    no_contact[..., HUMANML3D.slices.contacts] = 0.0
    gated = grounded_transitions(joints, HUMANML3D, FootPlantConfig(use_contacts=True), no_contact, mask)
    assert by_height[..., 0].any() and not gated.any()


def test_kit_millimetres_are_planted_like_metres() -> None:
    kit = get_skeleton("kit")
    x = torch.zeros(1, 30, kit.feature_dim)
    chain = leg_chains(kit)[0]
    ric = x[..., kit.slices.ric].reshape(1, 30, kit.n_joints - 1, 3)
    for k, j in enumerate(chain):  # a vertical leg, toe 10 mm above the floor; below the hip it slides 100 mm
        ric[:, :, j - 1] = torch.tensor([100.0, 200.0 * (len(chain) - 1 - k) + 10.0, 0.0])
        if k > 0:
            ric[:, :, j - 1, 2] = torch.linspace(0, 100, 30)
    x[..., kit.slices.ric] = ric.reshape(1, 30, -1)
    mask = torch.ones(1, 30, dtype=torch.bool)
    after = recover_from_ric(plant_feet(x, kit, FootPlantConfig(), mask), kit)
    toe = after[0, :, chain[-1]]
    # Read as metres, 10 mm would not count as grounded (no planting) and the steps would blow up.
    assert torch.isfinite(after).all() and (toe[-1, 2] - toe[0, 2]).abs() < 0.7 * 100


@pytest.mark.parametrize(("field", "value"), [("iters", -1), ("step", float("nan")), ("step", 0.2), ("height", -0.1), ("bone_weight", float("inf"))])
def test_bad_settings_are_named(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=f"foot planting {field}"):
        FootPlantConfig(**{field: value})


@pytest.mark.skipif(kinematics.backend() != "rust", reason="the Rust extension is not built")
@pytest.mark.parametrize("chain", [4, 3])
def test_the_rust_descent_takes_the_torch_loops_steps(chain: int) -> None:
    """The CPU path (``ikmo_kin::plant_descend``) against the torch loop it replaced, the
    reference on other devices: the same legs to a micrometre, fixed frames and hips exact."""
    from ikmo.diffusion.foot_plant import _bone_lengths, descend_legs

    cfg = FootPlantConfig()
    joints = recover_from_ric(sliding_features(80, seed=3))
    index = torch.tensor([c[-chain:] if chain < 4 else c for c in leg_chains(HUMANML3D)])  # 3: knee, ankle, toe as a chain
    legs = joints[:, :, index]
    legs = legs + torch.randn(legs.shape, generator=torch.Generator().manual_seed(5)) * 0.01
    planted = torch.ones(legs.shape[0], legs.shape[1] - 1, 2, dtype=torch.bool)
    planted[:, ::7] = False
    rest = torch.nanmedian(_bone_lengths(legs), dim=1, keepdim=True).values
    movable = torch.ones(legs.shape[:2], dtype=torch.bool)
    movable[:, ::11] = False
    ref = descend_legs(legs, planted, rest, movable, cfg, backend="torch")
    fast = descend_legs(legs, planted, rest, movable, cfg, backend="rust")
    assert (ref - legs).abs().max() > 1e-3  # it moved the legs
    assert (fast - ref).abs().max() < 1e-6
    assert torch.equal(fast[:, ::11], legs[:, ::11]) and torch.equal(fast[..., 0, :], legs[..., 0, :])
