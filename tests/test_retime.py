"""Speed augmentation (ikmo.data.retime): a re-timed clip's path is the original path sampled at
the new rate, the round trip at factor 1 gives the clip back, and training draws it
deterministically."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from ikmo import kinematics
from ikmo.data.dataset import MotionDataset
from ikmo.data.retime import retime_features, retime_joints, retimed_length
from ikmo.skeleton import HUMANML3D, get_skeleton
from ikmo.train import load_train_config
from ikmo.train.batches import Sharding, StepBatches
from ikmo.train.config import ConfigError
from tests.model_fixtures import make_dataset


@pytest.fixture(scope="module")
def real_features(shared: Path) -> np.ndarray:
    path = shared / "reference" / "humanml3d" / "new_joints" / "012314.npy"
    if not path.is_file():
        pytest.skip(f"needs {path}")
    return kinematics.features_from_joints(np.load(path).astype(np.float32))


def test_factor_one_gives_the_clip_back(real_features: np.ndarray) -> None:
    again = retime_features(real_features, 1.0, HUMANML3D)
    assert again.shape == real_features.shape
    np.testing.assert_allclose(kinematics.recover_joints(again), kinematics.recover_joints(real_features), atol=1e-4)


@pytest.mark.parametrize("factor", [2.0, 0.5, 1.25, 0.8])
def test_the_retimed_path_is_the_original_sampled_at_the_new_rate(real_features: np.ndarray, factor: float) -> None:
    """Frame k of the re-timed clip is the original at time k·factor: the pelvis exactly (the
    root is integrated to world positions first, not a velocity resampled), every joint exactly
    where k·factor is a whole frame; between frames the processing gives the bones back their
    lengths, which linear interpolation shortens where a limb turns fast (0.3 mm on average)."""
    joints = kinematics.recover_joints(real_features)
    moved = kinematics.recover_joints(retime_features(real_features, factor, HUMANML3D))
    assert len(moved) == retimed_length(len(joints), factor)
    times = np.arange(len(moved)) * factor
    inside = times <= len(joints) - 1
    frames = np.arange(len(joints))
    expected = np.stack([[np.interp(times[inside], frames, joints[:, j, c]) for c in range(3)] for j in range(joints.shape[1])])
    expected = expected.transpose(2, 0, 1)  # [T', J, 3]
    gap = np.linalg.norm(moved[inside] - expected, axis=-1)
    assert gap[:, 0].max() < 1e-5
    whole = np.isclose(times[inside], np.round(times[inside]))
    assert whole.any() and gap[whole].max() < 1e-5
    assert gap.mean() < 1e-3 and gap.max() < 0.08


def test_bad_factors_and_skeletons_are_refused(real_features: np.ndarray) -> None:
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="speed factor"):
            retime_joints(np.zeros((5, 22, 3)), bad)
    with pytest.raises(ValueError, match="HumanML3D"):
        retime_features(np.zeros((5, 251), np.float32), 1.2, get_skeleton("kit"))
    with pytest.raises(ConfigError, match="speed_augment"):
        load_train_config(None, speed_augment=[0.3, 1.0])
    with pytest.raises(ConfigError, match="speed_augment"):
        load_train_config(None, speed_augment=[1.5, 1.2])
    with pytest.raises(ConfigError, match="speed_share"):
        load_train_config(None, speed_augment=[0.8, 1.25], speed_share=2.0)


def test_training_batches_draw_the_speed_deterministically(tmp_path: Path) -> None:
    ds = MotionDataset(make_dataset(tmp_path / "ds", n=8, frames=60), "train", warn=False)
    plain = StepBatches(ds, 4, 0, Sharding(), 0, 4)
    fast = StepBatches(ds, 4, 0, Sharding(), 0, 4, speed=(2.0, 2.0), speed_share=1.0)
    again = StepBatches(ds, 4, 0, Sharding(), 0, 4, speed=(2.0, 2.0), speed_share=1.0)
    a, b = fast[1], again[1]
    assert torch.equal(a["motion"], b["motion"]) and a["caption"] == b["caption"]
    # Twice the speed: every clip has about half the frames to crop from.
    assert a["length"].max() <= (plain[1]["length"].max() + 1) // 2 + ds.unit_length


def test_a_run_with_speed_augmentation_trains(tmp_path: Path) -> None:
    from ikmo.train import train

    data = make_dataset(tmp_path / "ds", n=8, frames=48)
    cfg = load_train_config(None, task="base", data=str(data), out=str(tmp_path / "run"), preset="tiny", steps=3, batch_size=4,
                            num_workers=0, save_every=3, log_every=1, warmup=1, speed_augment=[0.8, 1.25], speed_share=1.0)  # fmt: skip
    result = train(cfg, progress=False)
    assert result.steps == 3 and np.isfinite(result.last_loss)
    kit = make_dataset(tmp_path / "kit", n=8, frames=48, skeleton="kit")
    with pytest.raises(ConfigError, match="HumanML3D"):
        train(load_train_config(None, task="base", data=str(kit), out=str(tmp_path / "k"), preset="tiny", steps=1, batch_size=4,
                                num_workers=0, speed_augment=[0.8, 1.25]), progress=False)  # fmt: skip
