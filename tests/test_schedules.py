"""Named sampling schedules: one definition that ``ikmo generate``, ``ikmo serve``, the
evaluation's default protocol and the options of the library share, and a default whose
finished motion meets its controls."""

from __future__ import annotations

import numpy as np
import pytest

from ikmo.diffusion import GuidanceConfig
from ikmo.eval.protocol import PROTOCOLS, EvalProtocol
from ikmo.generate import build_spec, options_from_flags
from ikmo.pipeline import GenerationOptions, IKMoPipeline
from ikmo.schedules import DEFAULT_SCHEDULE, SCHEDULES, get_schedule


def test_the_library_cli_and_evaluation_share_the_default_schedule() -> None:
    fast = get_schedule(None)
    assert fast.name == DEFAULT_SCHEDULE and fast.steps < SCHEDULES["full"].steps
    opts = GenerationOptions()
    assert opts.steps == fast.steps and opts.optimization == fast.guidance_config() and opts.cfg_min_t == fast.cfg_min_t
    flags = options_from_flags(steps=None, guidance_scale=2.5, seed=0, controlnet=True, optimization=True, tau=None)
    assert flags.steps == fast.steps and flags.optimization == opts.optimization and flags.cfg_min_t == fast.cfg_min_t
    default = PROTOCOLS["default"]
    assert default.steps == fast.steps and default.guidance == fast.guidance and default.cfg_min_t == fast.cfg_min_t


def test_the_full_schedule_is_the_previous_default() -> None:
    """``full``: 100 steps and GuidanceConfig's own settings (refinement retries on), so an
    evaluation of it keeps the settings, and the kept shards, of a run made before schedules."""
    full = options_from_flags(steps=None, guidance_scale=2.5, seed=0, controlnet=True, optimization=True, tau=None, schedule="full")
    assert full.steps == 100 and full.optimization == GuidanceConfig() and full.cfg_min_t == 0
    assert GuidanceConfig().retry_rounds > 0 and get_schedule(None).guidance_config().retry_rounds == 0
    from ikmo.eval.cli import _protocol

    none = {"motions": None, "limit": None}
    assert _protocol("default", False, False, "full", **none).to_dict() == EvalProtocol(steps=100, guidance={}, cfg_min_t=0).to_dict()
    assert _protocol("default", False, False, None, steps=30, **none).steps == 30


def test_steps_and_tau_override_a_schedule_and_a_wrong_name_is_named() -> None:
    opts = options_from_flags(steps=7, guidance_scale=2.5, seed=0, controlnet=True, optimization=True, tau=5.0, schedule="full")
    assert opts.steps == 7 and opts.optimization == GuidanceConfig(tau=5.0)
    with pytest.raises(ValueError, match="fast, full"):
        get_schedule("slow")


@pytest.fixture(scope="module")
def pipeline() -> IKMoPipeline:
    return IKMoPipeline.from_pretrained()


def test_the_default_schedule_meets_the_controls_in_the_finished_motion(pipeline) -> None:
    spec = build_spec("a person walks forward", trajectory="line:length=2", keyframes=["pose:arms-up@40"], length=80)
    motion = pipeline.generate_spec(spec, options=GenerationOptions(progress=False))[0]
    assert motion.meta["steps"] == get_schedule(None).steps
    on = motion.traj_mask
    assert np.abs(motion.joints[on, 0] - motion.traj[on]).max() < 1e-3
    from ikmo.agents.poses import library_pose

    want = library_pose("arms-up")
    got = motion.joints[40] - motion.joints[40, :1]
    assert np.abs(got[:, 1] - (want[:, 1] - want[0, 1])).max() < 0.02


def test_text_guidance_runs_only_on_the_steps_from_cfg_min_t(pipeline, monkeypatch) -> None:
    """Below ``cfg_min_t`` the denoiser runs the conditional pass alone (batch 1, not 2):
    the steps from the threshold on are those of plain classifier-free guidance."""
    from ikmo.diffusion.scheduler import DiffusionScheduler

    batches: list[int] = []
    forward = type(pipeline.denoiser).forward

    def counting(self, x, *args, **kwargs):
        batches.append(int(x.shape[0]))
        return forward(self, x, *args, **kwargs)

    monkeypatch.setattr(type(pipeline.denoiser), "forward", counting)
    spec = build_spec("a person walks forward", trajectory="line:length=1", length=40)
    steps = DiffusionScheduler(pipeline.schedule).set_timesteps(8).tolist()
    for threshold in (0, 300, 10_000):
        batches.clear()
        pipeline.generate_spec(spec, options=GenerationOptions(steps=8, cfg_min_t=threshold, progress=False))
        assert batches == [2 if t >= threshold else 1 for t in steps]
