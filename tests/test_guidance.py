"""Motion Optimization: the density preconditioner, and that the guided posterior mean moves
toward its controls on both backends (sparse and dense controls)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ikmo import kin
from ikmo.control import Controls
from ikmo.diffusion import GuidanceConfig
from ikmo.diffusion.guidance import MotionOptimization
from ikmo.skeleton import HUMANML3D
from tests.kin_fixtures import random_motion

FRAMES = 48


@pytest.fixture(scope="module")
def setup():
    rng = np.random.default_rng(3)
    walks = [random_motion(rng, FRAMES + 1, walk=2.0) for _ in range(6)]
    feats = np.stack([kin.features_from_joints(w) for w in walks]).astype(np.float32)  # [6, T, 263]
    mean = feats.reshape(-1, feats.shape[-1]).mean(0)
    std = feats.reshape(-1, feats.shape[-1]).std(0) + 1e-2
    target = kin.recover_joints(feats[0])  # what the guidance should reach, in its own frame
    start = (feats[1:2] - mean) / std  # a different motion to start from
    return torch.from_numpy(mean), torch.from_numpy(std), torch.from_numpy(target[None]), torch.from_numpy(start)


def _controls(target: torch.Tensor, traj_frames, pose_frames) -> Controls:
    t = target.shape[1]
    tm = torch.zeros(1, t, dtype=torch.bool)
    pm = torch.zeros(1, t, dtype=torch.bool)
    tm[0, traj_frames] = True
    pm[0, pose_frames] = True
    return Controls(target[:, :, 0] * tm[..., None], tm, target * pm[..., None, None], pm)


def test_one_control_leaves_the_gradient_unscaled(setup) -> None:
    mean, std, target, _ = setup
    mo = MotionOptimization(GuidanceConfig(), _controls(target, [20], [30]), mean, std, HUMANML3D)
    assert torch.equal(mo.density_scale(263), torch.ones(1, FRAMES, 263))


def test_dense_controls_are_scaled_by_their_count(setup) -> None:
    mean, std, target, _ = setup
    traj = list(range(0, FRAMES, 2))
    mo = MotionOptimization(GuidanceConfig(), _controls(target, traj, [5, 25, 40]), mean, std, HUMANML3D)
    s = mo.density_scale(263)[0]
    assert torch.all(s[:, 4:] == 3)  # three keyframes
    assert torch.all(s[:, 3] == len(traj))  # the root height acts frame by frame
    after = np.array([sum(1 for n in traj if n > k) for k in range(FRAMES)])
    expected = len(traj) / np.maximum(after, 1)
    np.testing.assert_allclose(s[:, 0].numpy(), expected, rtol=1e-6)
    np.testing.assert_allclose(s[:, 1].numpy(), expected, rtol=1e-6)


def _final_losses(setup, cfg: GuidanceConfig, traj_frames, pose_frames) -> tuple[float, float]:
    mean, std, target, start = setup
    controls = _controls(target, traj_frames, pose_frames)
    mo = MotionOptimization(cfg, controls, mean, std, HUMANML3D)
    x = start.clone()
    for t in (900, 600, 300, 100, 5):  # four early steps and one late one (annealed)
        x = mo(x, torch.tensor([0.05 if t > 10 else 0.01]), t)
    res = kin.guidance_loss_grad(x.numpy(), mean.numpy(), std.numpy(), controls.traj.numpy(), controls.traj_mask.numpy(),
                                 controls.poses.numpy(), controls.pose_mask.numpy())  # fmt: skip
    return float(res.l_traj[0]), float(res.l_pose[0])


@pytest.mark.parametrize("backend", ["rust", "torch"])
def test_dense_controls_are_followed_much_better_with_the_preconditioner(setup, backend) -> None:
    dense = list(range(FRAMES))
    start = _final_losses(setup, GuidanceConfig(tau=0.0), dense, dense)
    plain = _final_losses(setup, GuidanceConfig(density_scaled=False, late_iters=50, backend=backend), dense, dense)
    scaled = _final_losses(setup, GuidanceConfig(density_scaled=True, late_iters=50, backend=backend), dense, dense)
    # Same step count and strength: the preconditioned steps get further on both terms.
    assert plain[0] < start[0] and plain[1] < start[1], (start, plain)
    assert scaled[0] < 0.85 * plain[0] and scaled[1] < 0.9 * plain[1], (start, plain, scaled)


def test_a_single_keyframe_is_reached(setup) -> None:
    start = _final_losses(setup, GuidanceConfig(tau=0.0), [30], [30])
    end = _final_losses(setup, GuidanceConfig(late_iters=50), [30], [30])
    assert end[0] < 0.2 * start[0] and end[1] < 0.5 * start[1], (start, end)
