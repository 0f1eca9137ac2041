"""Schedules and the scheduler, run against toy model functions (diffusers' common tests)."""

from __future__ import annotations

import itertools

import pytest
import torch

from ikmo.diffusion import DiffusionScheduler, NoiseSchedule


@pytest.fixture(params=["cosine", "linear"])
def schedule(request) -> NoiseSchedule:
    return NoiseSchedule.named(request.param, 1000)


def test_alpha_bar_decreases_to_almost_zero(schedule) -> None:
    ab = schedule.alphas_cumprod
    assert torch.all(ab[1:] < ab[:-1])
    assert ab[0] > 0.99
    assert ab[-1] < 1e-3


def test_set_timesteps_contract(schedule) -> None:
    s = DiffusionScheduler(schedule)
    with pytest.raises(ValueError, match="set_timesteps"):
        s.step(torch.zeros(1, 2, 3), 999, torch.zeros(1, 2, 3))
    with pytest.raises(ValueError, match=r"1\.\.1000"):
        s.set_timesteps(1001)
    ts = s.set_timesteps(100)
    assert len(ts) == 100
    assert ts[0] == 999
    assert ts[-1] == 0
    assert torch.all(ts[1:] < ts[:-1])
    assert len(s.set_timesteps()) == 1000


def test_ddpm_posterior_matches_the_closed_form(schedule) -> None:
    s = DiffusionScheduler(schedule, eta=1.0)
    s.set_timesteps()
    g = torch.Generator().manual_seed(0)
    x0, xt = torch.randn(2, 4, 5, generator=g), torch.randn(2, 4, 5, generator=g)
    ab = schedule.alphas_cumprod
    for t in (999, 500, 1):
        mean, var = s.posterior(x0, t, xt)
        beta = float(schedule.betas[t])
        ab_t, ab_prev = float(ab[t]), float(ab[t - 1])
        ref_mean = ab_prev**0.5 * beta / (1 - ab_t) * x0 + (1 - beta) ** 0.5 * (1 - ab_prev) / (1 - ab_t) * xt
        ref_var = beta * (1 - ab_prev) / (1 - ab_t)
        assert torch.allclose(mean, ref_mean, atol=1e-5)
        assert abs(float(var[0]) - ref_var) < 1e-6 * max(ref_var, 1e-3)


@pytest.mark.parametrize(("steps", "eta"), [(None, 1.0), (100, 1.0), (50, 0.0)])
def test_an_oracle_denoiser_recovers_the_data(schedule, steps, eta) -> None:
    """With a model that always predicts the true x0, every sampler must end at x0."""
    target = torch.linspace(-2, 2, 30).view(1, 10, 3)
    s = DiffusionScheduler(schedule, eta=eta)
    g = torch.Generator().manual_seed(1)
    x = s.init_noise(target.shape, g)
    for t in s.set_timesteps(steps).tolist():
        x = s.step(target, t, x, generator=g).prev_sample
    assert torch.allclose(x, target, atol=1e-4)


def test_ddim_is_deterministic(schedule) -> None:
    s = DiffusionScheduler(schedule, eta=0.0)
    s.set_timesteps(20)
    x0, xt = torch.randn(1, 3, 3), torch.randn(1, 3, 3)
    a = s.step(x0, int(s.timesteps[3]), xt, generator=torch.Generator().manual_seed(1)).prev_sample
    b = s.step(x0, int(s.timesteps[3]), xt, generator=torch.Generator().manual_seed(2)).prev_sample
    assert torch.equal(a, b)


def test_mean_hook_acts_before_the_noise(schedule) -> None:
    s = DiffusionScheduler(schedule, eta=1.0)
    s.set_timesteps(10)
    x0, xt = torch.zeros(1, 2, 2), torch.zeros(1, 2, 2)
    out = s.step(x0, 0, xt, mean_hook=lambda m, v: m + 1.0)
    assert torch.equal(out.prev_sample, torch.ones(1, 2, 2))  # last step: no noise


def test_add_noise_statistics(schedule) -> None:
    x0 = torch.ones(20000)
    noise = torch.randn(20000, generator=torch.Generator().manual_seed(0))
    t = torch.full((20000,), 500)
    xt = schedule.add_noise(x0[:, None], noise[:, None], t)[:, 0]
    ab = float(schedule.alphas_cumprod[500])
    assert abs(float(xt.mean()) - ab**0.5) < 0.02
    assert abs(float(xt.var()) - (1 - ab)) < 0.03


def test_unknown_schedule() -> None:
    with pytest.raises(ValueError, match="cosine"):
        NoiseSchedule.named("sigmoid", 1000)


def test_guidance_variance_is_the_posterior_variance_of_a_step_of_at_least_the_stride(schedule) -> None:
    """Coarse respaced steps keep their own posterior variance; finer ones (the full chain) get
    that of a step of ``min_stride`` original steps, so both guide their noisy start alike."""
    scheduler = DiffusionScheduler(schedule, eta=1.0)
    coarse = scheduler.set_timesteps(10).tolist()
    x = torch.zeros(1, 4, 3)
    for t, t_next in itertools.pairwise(coarse):
        _, var = scheduler.posterior(x, t, x)
        assert scheduler.guidance_variance(t, t_next, 10) == pytest.approx(float(var[0]), rel=1e-5)
    full = DiffusionScheduler(schedule, eta=1.0)
    full.set_timesteps()
    ab = schedule.alphas_cumprod
    t = 500
    expected = (1 - ab[t - 10]) / (1 - ab[t]) * (1 - ab[t] / ab[t - 10])
    assert full.guidance_variance(t, t - 1, 10) == pytest.approx(float(expected), rel=1e-5)
    assert full.guidance_variance(t, t - 1, 1) == pytest.approx(float(full.posterior(x, t, x)[1][0]), rel=1e-5)
    assert full.guidance_variance(0, -1, 10) == 0.0  # the last step adds no noise
