"""Motion Optimization: the density preconditioner, and that the guided posterior mean moves
toward its controls on both backends (sparse and dense controls)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from ikmo import kinematics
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
    feats = np.stack([kinematics.features_from_joints(w) for w in walks]).astype(np.float32)  # [6, T, 263]
    mean = feats.reshape(-1, feats.shape[-1]).mean(0)
    std = feats.reshape(-1, feats.shape[-1]).std(0) + 1e-2
    target = kinematics.recover_joints(feats[0])  # what the guidance should reach, in its own frame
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


def _final_losses(setup, cfg: GuidanceConfig, traj_frames, pose_frames, optimizer=MotionOptimization) -> tuple[float, float]:
    mean, std, target, start = setup
    controls = _controls(target, traj_frames, pose_frames)
    mo = optimizer(cfg, controls, mean, std, HUMANML3D)
    x = start.clone()
    # Four early steps, then the step landing on t = 0, which runs the late block (annealed).
    for t, t_next in ((900, None), (600, None), (300, None), (100, None), (5, 0)):
        x = mo(x, torch.tensor([0.05 if t > 10 else 0.01]), t, t_next)
    res = kinematics.guidance_loss_grad(x.numpy(), mean.numpy(), std.numpy(), controls.traj.numpy(), controls.traj_mask.numpy(),
                                 controls.poses.numpy(), controls.pose_mask.numpy())  # fmt: skip
    return float(res.l_traj[0]), float(res.l_pose[0])


class _WithoutDensityScale(MotionOptimization):
    """The paper's plain step: every gradient entry unscaled by the number of controls."""

    def density_scale(self, feature_dim: int) -> torch.Tensor:
        return torch.ones(self.controls.batch, self.controls.frames, feature_dim)


@pytest.mark.parametrize("backend", ["rust", "torch"])
def test_dense_controls_are_followed_much_better_with_the_preconditioner(setup, backend) -> None:
    dense = list(range(FRAMES))
    cfg = GuidanceConfig(late_iters=50, backend=backend)
    start = _final_losses(setup, GuidanceConfig(tau=0.0), dense, dense)
    plain = _final_losses(setup, cfg, dense, dense, optimizer=_WithoutDensityScale)
    scaled = _final_losses(setup, cfg, dense, dense)
    # Same step count and strength: the preconditioned steps get further on both terms.
    assert plain[0] < start[0] and plain[1] < start[1], (start, plain)
    assert scaled[0] < 0.85 * plain[0] and scaled[1] < 0.9 * plain[1], (start, plain, scaled)


def test_a_single_keyframe_is_reached(setup) -> None:
    start = _final_losses(setup, GuidanceConfig(tau=0.0), [30], [30])
    end = _final_losses(setup, GuidanceConfig(late_iters=50), [30], [30])
    assert end[0] < 0.2 * start[0] and end[1] < 0.5 * start[1], (start, end)


@pytest.mark.parametrize("objective", ["ikmo", "joints"])
@pytest.mark.parametrize("t", [500, 5])  # an early step, and the step landing on t = 0 (late block, annealed)
def test_the_fused_rust_loop_takes_the_same_steps_as_the_torch_loop(setup, objective, t) -> None:
    """``ikmo_kin::descend`` runs the inner loop in one call; it must follow the iterates of
    the reference loop (one torch-twin gradient per step) step for step."""
    mean, std, target, start = setup
    controls = _controls(target, [3, 17, 30, 47], [10, 30])
    x0 = start + 0.3 * torch.randn(start.shape, generator=torch.Generator().manual_seed(0))
    var = torch.tensor([0.02])
    out = {}
    for backend in ("rust", "torch"):
        # OmniControl's summed loss takes much larger steps: a smaller τ keeps them stable.
        tau = 20.0 if objective == "ikmo" else 1.0
        cfg = GuidanceConfig(objective=objective, tau=tau, early_iters=7, late_iters=9, min_variance=0.01, backend=backend)
        mo = MotionOptimization(cfg, controls, mean, std, HUMANML3D)
        out[backend] = (mo(x0.clone(), var, t, 0 if t < 10 else None), mo.last_losses)
    moved = (out["torch"][0] - x0).abs().max()
    assert moved > 1e-3  # the steps did something
    np.testing.assert_allclose(out["rust"][0].numpy(), out["torch"][0].numpy(), atol=1e-4 * float(moved) + 1e-6)
    for a, b in zip(out["rust"][1], out["torch"][1], strict=True):
        np.testing.assert_allclose(a.numpy(), b.numpy(), rtol=1e-4, atol=1e-6)


def test_the_fused_loop_rejects_a_step_of_the_wrong_shape(setup) -> None:
    mean, std, target, start = setup
    c = _controls(target, [3], [10])
    z = start.numpy().copy()
    args = (mean.numpy(), std.numpy(), c.traj.numpy(), c.traj_mask.numpy(), c.poses.numpy(), c.pose_mask.numpy(), "humanml3d")
    with pytest.raises(ValueError, match="step"):
        kinematics.guidance_descend(z, *args, np.ones(2, np.float32), None, 3, False)
    with pytest.raises(ValueError, match="precondition"):
        kinematics.guidance_descend(z, *args, np.ones(1, np.float32), np.ones((1, 5, 263), np.float32), 3, False)
    np.testing.assert_array_equal(z, start.numpy())  # nothing was changed


def test_the_rotational_velocity_takes_damped_steps(setup) -> None:
    mean, std, target, _ = setup
    mo = MotionOptimization(GuidanceConfig(rotation_scale=0.1), _controls(target, [5, 20], [20]), mean, std, HUMANML3D)
    p, d = mo.preconditioner(263), mo.density_scale(263)
    torch.testing.assert_close(p[..., 0], 0.1 * d[..., 0])
    torch.testing.assert_close(p[..., 1:], d[..., 1:])
    plain = MotionOptimization(GuidanceConfig(rotation_scale=1.0), _controls(target, [5], [5]), mean, std, HUMANML3D)
    assert plain.preconditioner(263) is None  # all ones: the kernel skips it


@pytest.mark.parametrize("field", ["rotation_scale", "smooth_frames"])
@pytest.mark.parametrize("value", [-1.0, float("nan")])
def test_a_bad_preconditioner_setting_is_refused_by_name(field, value) -> None:
    with pytest.raises(ValueError, match=field):
        GuidanceConfig(**{field: value})


@pytest.mark.parametrize("steps", [2, 10, 100, 1000])
def test_every_sampler_runs_the_same_iterations_in_the_same_places(setup, steps) -> None:
    """The late block lands, whole and annealed, on the step before t = 0 and the refinement
    on t = 0, whatever the number of steps; the early iterations add up to the full chain's."""
    from ikmo.diffusion.schedule import NoiseSchedule
    from ikmo.diffusion.scheduler import DiffusionScheduler

    mean, std, target, _ = setup
    cfg = GuidanceConfig(early_iters=3, late_iters=50, late_t=10, final_iters=700)
    mo = MotionOptimization(cfg, _controls(target, [3], [10]), mean, std, HUMANML3D)
    schedule = DiffusionScheduler(NoiseSchedule.named("cosine", 1000)).set_timesteps(steps).tolist()
    pairs = list(zip(schedule, [*schedule[1:], -1], strict=True))
    iters = [mo.iterations(t, t_next) for t, t_next in pairs]
    annealed = [mo.annealed(t, t_next) for t, t_next in pairs]
    early_steps = 999 - (cfg.late_t - 1)  # original steps 10..999
    assert sum(iters) == early_steps * 3 + (cfg.late_t - 1) * 50 + 700
    landing = [i for i, (_, t_next) in enumerate(pairs) if t_next in (0, -1)]
    assert annealed == [i in landing for i in range(len(pairs))]
    assert iters[-1] == 700 and iters[-2] == (cfg.late_t - 1) * 50 + max(schedule[-2] - (cfg.late_t - 1), 0) * 3


def test_early_cap_bounds_each_step_s_early_iterations_and_keeps_the_late_block(setup) -> None:
    """``early_cap``: a few-step chain's early steps run at most that many iterations each;
    the late block and the refinement are left whole, and a cap above every step changes nothing."""
    from ikmo.diffusion.schedule import NoiseSchedule
    from ikmo.diffusion.scheduler import DiffusionScheduler

    mean, std, target, _ = setup
    schedule = DiffusionScheduler(NoiseSchedule.named("cosine", 1000)).set_timesteps(8).tolist()
    pairs = list(zip(schedule, [*schedule[1:], -1], strict=True))
    base = GuidanceConfig(early_iters=3, late_iters=50, late_t=10, final_iters=700)
    plain, capped, loose = (
        [MotionOptimization(cfg, _controls(target, [3], [10]), mean, std, HUMANML3D).iterations(t, t_next) for t, t_next in pairs]
        for cfg in (base, replace(base, early_cap=100), replace(base, early_cap=10_000))
    )  # fmt: skip
    late = (base.late_t - 1) * base.late_iters
    assert loose == plain
    assert capped[:-2] == [min(n, 100) for n in plain[:-2]] and max(capped[:-2]) == 100 < max(plain[:-2])
    assert capped[-2] == late + min(plain[-2] - late, 100) and capped[-1] == plain[-1] == 700
    with pytest.raises(ValueError, match="early_cap"):
        GuidanceConfig(early_cap=-1)


def test_smoothing_keeps_each_controlled_frame_s_own_update(setup) -> None:
    """Dense controls pass through unmixed (averaging them low-passed their detail away); a
    lone keyframe keeps its update and its uncontrolled neighbours follow it; between
    keyframes the update is interpolated."""
    mean, std, target, _ = setup
    update = torch.randn(1, FRAMES, 263, generator=torch.Generator().manual_seed(1))
    dense = list(range(FRAMES))
    mo = MotionOptimization(GuidanceConfig(smooth_frames=3.0), _controls(target, dense, dense), mean, std, HUMANML3D)
    torch.testing.assert_close(mo.smoothed(update), update)
    lone = torch.zeros_like(update)
    lone[0, 20] = update[0, 20]
    mo = MotionOptimization(GuidanceConfig(smooth_frames=3.0), _controls(target, [20], [20]), mean, std, HUMANML3D)
    out = mo.smoothed(lone)
    torch.testing.assert_close(out[0, 20], lone[0, 20])
    torch.testing.assert_close(out[0, 22, 3:], np.exp(-4 / 18) * lone[0, 20, 3:])
    assert torch.all(out[0, 22, :3] == 0)  # root velocities are not spread
    # Between two keyframes a frame interpolates their updates, each damped by its Gaussian
    # weight; frames out of reach of every control stay still.
    mo = MotionOptimization(GuidanceConfig(smooth_frames=3.0), _controls(target, [20, 24], [20, 24]), mean, std, HUMANML3D)
    out = mo.smoothed(update)
    g = np.exp(-np.array([1.0, 3.0]) ** 2 / 18)
    torch.testing.assert_close(out[0, 21, 3:], g[0] * 0.75 * update[0, 20, 3:] + g[1] * 0.25 * update[0, 24, 3:])
    assert torch.all(out[0, :10, 3:] == 0) and torch.equal(out[0, 24], update[0, 24])


def test_a_sequence_still_missing_a_target_is_refined_again_and_the_others_are_not(setup) -> None:
    mean, std, target, start = setup
    own = torch.from_numpy(kinematics.recover_joints((start * std + mean).numpy()))  # the start's own joints: met already
    far, met = _controls(target, [10, 20], [30]), _controls(own, [10, 20], [30])
    controls = Controls(*(torch.cat([getattr(far, k), getattr(met, k)]) for k in ("traj", "traj_mask", "poses", "pose_mask")))
    x = torch.cat([start, start])
    once = GuidanceConfig(final_iters=3, retry_rounds=0)
    again = GuidanceConfig(final_iters=3, retry_rounds=4, retry_distance=0.05)
    a = MotionOptimization(once, controls, mean, std, HUMANML3D)(x, torch.zeros(2), 0)
    b_mo = MotionOptimization(again, controls, mean, std, HUMANML3D)
    b = b_mo(x, torch.zeros(2), 0)
    miss_a, miss_b = b_mo.worst_miss(a), b_mo.worst_miss(b)
    assert miss_a[0] > 0.05 and miss_b[0] < 0.8 * miss_a[0], (miss_a, miss_b)
    assert miss_a[1] < 0.05 and torch.equal(a[1], b[1])


def test_a_bad_retry_distance_is_refused_by_name() -> None:
    for value in (0.0, float("nan")):
        with pytest.raises(ValueError, match="retry_distance"):
            GuidanceConfig(retry_distance=value)


# --- Per-joint keyframes: left-out joints pull on nothing, on both backends ------------------

needs_rust_joint_mask = pytest.mark.skipif(
    not kinematics._rust.has_joint_mask(), reason="this build of ikmo._kin has no pose_joint_mask yet"
)


def _partial(controls: Controls, guessed: float | None = None) -> Controls:
    """The controls with only the pelvis and the left leg kept on each keyframe; the left-out
    joints' targets replaced by ``guessed`` (NaN: an estimator could not see them)."""
    keep = torch.zeros_like(controls.joint_mask)
    keep[..., [0, 1, 4, 7, 10]] = True
    poses = controls.poses.clone()
    if guessed is not None:
        poses[~keep] = guessed
    return Controls(controls.traj, controls.traj_mask, poses, controls.pose_mask, keep)


def test_a_full_joint_mask_takes_the_plain_path(setup) -> None:
    mean, std, target, _ = setup
    mo = MotionOptimization(GuidanceConfig(), _controls(target, [3], [10]), mean, std, HUMANML3D)
    assert mo.joint_mask is None
    mo = MotionOptimization(GuidanceConfig(), _partial(_controls(target, [3], [10])), mean, std, HUMANML3D)
    assert mo.joint_mask is not None and mo.joint_mask.shape == (1, FRAMES, 22)


def _guided(setup, controls: Controls, backend: str, objective: str = "ikmo", t: int = 5) -> torch.Tensor:
    mean, std, _, start = setup
    tau = 20.0 if objective == "ikmo" else 1.0
    cfg = GuidanceConfig(objective=objective, tau=tau, early_iters=7, late_iters=9, min_variance=0.01, backend=backend)
    x0 = start + 0.3 * torch.randn(start.shape, generator=torch.Generator().manual_seed(0))
    return MotionOptimization(cfg, controls, mean, std, HUMANML3D)(x0, torch.tensor([0.02]), t, 0 if t < 10 else None)


@pytest.mark.parametrize("objective", ["ikmo", "joints"])
@pytest.mark.parametrize("backend", ["torch", pytest.param("rust", marks=needs_rust_joint_mask)])
def test_left_out_joints_pull_on_nothing(setup, backend, objective) -> None:
    _, _, target, _ = setup
    controls = _controls(target, [3, 30], [10, 30])
    full = _guided(setup, controls, backend, objective)
    kept = _guided(setup, _partial(controls), backend, objective)
    moved = _guided(setup, _partial(controls, guessed=5.0), backend, objective)
    torch.testing.assert_close(moved, kept, rtol=0, atol=0)  # the left-out targets are never read
    assert (full - kept).abs().max() > 1e-3  # and the mask does change the descent


@needs_rust_joint_mask
@pytest.mark.parametrize("t", [500, 5])
def test_the_fused_rust_loop_follows_the_torch_loop_with_a_partial_joint_mask(setup, t) -> None:
    _, _, target, start = setup
    controls = _partial(_controls(target, [3, 17, 30, 47], [10, 30]), guessed=float("nan"))
    rust, torch_loop = (_guided(setup, controls, backend, t=t) for backend in ("rust", "torch"))
    moved = (torch_loop - start).abs().max()
    np.testing.assert_allclose(rust.numpy(), torch_loop.numpy(), atol=1e-4 * float(moved) + 1e-6)


def test_the_retry_check_reads_only_the_kept_joints(setup) -> None:
    mean, std, _, start = setup
    own = torch.from_numpy(kinematics.recover_joints((start * std + mean).numpy()))  # every target met
    met = _controls(own, [10], [30])
    mo = MotionOptimization(GuidanceConfig(), _partial(met, guessed=50.0), mean, std, HUMANML3D)
    assert float(mo.worst_miss(start)[0]) < 1e-4
    off = _partial(met)
    off.poses[0, 30, 4, 2] += 2.0  # a kept joint 2 m off, mean over the 5 kept joints: 0.4 m
    mo = MotionOptimization(GuidanceConfig(), off, mean, std, HUMANML3D)
    assert abs(float(mo.worst_miss(start)[0]) - 0.4) < 1e-3
