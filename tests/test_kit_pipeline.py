"""The KIT-ML layout end to end: a tiny base + ControlNet trained on 251-dim millimetre data,
then sampled under a trajectory and a keyframe, with every stage (Motion Optimization, foot
planting) working in millimetres."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ikmo import kinematics
from ikmo.control import Controls
from ikmo.data.dataset import MotionDataset
from ikmo.model.checkpoint import Checkpoint
from ikmo.pipeline import GenerationOptions, IKMoPipeline
from ikmo.train import load_train_config, train
from tests.model_fixtures import make_dataset

FRAMES = 40


@pytest.fixture(scope="module")
def kit_model(tmp_path_factory):
    root = tmp_path_factory.mktemp("kit")
    data = make_dataset(root / "data", n=12, frames=48, skeleton="kit")
    common = dict(data=str(data), preset="tiny", batch_size=4, num_workers=0, save_every=10, log_every=5, warmup=2)
    base = train(load_train_config(None, task="base", out=str(root / "base"), steps=10, **common), progress=False)
    ctrl = train(load_train_config(None, task="control", out=str(root / "ctrl"), base=str(base.final), steps=10, **common), progress=False)
    return ctrl.final, data


def test_a_kit_model_follows_millimetre_controls(kit_model) -> None:
    path, data = kit_model
    pipe = IKMoPipeline(Checkpoint.load(path))
    assert pipe.skeleton.name == "kit" and pipe.ckpt.model_cfg.feature_dim == 251
    ds = MotionDataset(data, "test", warn=False)
    real = kinematics.recover_joints(ds.raw_motion(0)[:FRAMES], n_joints=21)  # [T, 21, 3] in mm
    traj_mask = np.zeros(FRAMES, bool)
    traj_mask[::4] = True
    pose_mask = np.zeros(FRAMES, bool)
    pose_mask[25] = True
    controls = Controls.from_numpy(real[:, 0] * traj_mask[:, None], traj_mask, real * pose_mask[:, None, None], pose_mask)
    gen = pipe.generate(["a person walks forward"], [FRAMES], controls, GenerationOptions(steps=10, seed=0, progress=False))
    assert gen.features.shape == (1, FRAMES, 251) and gen.joints.shape == (1, FRAMES, 21, 3)
    assert np.isfinite(gen.features).all()
    traj_err = np.linalg.norm(gen.joints[0, traj_mask, 0] - real[traj_mask, 0], axis=-1)
    assert traj_err.mean() < 30.0, traj_err  # millimetres
    pose = gen.joints[0, 25] - gen.joints[0, 25, :1]
    pose_err = np.linalg.norm(pose - (real[25] - real[25, :1]), axis=-1).mean()
    assert pose_err < 50.0, pose_err
    # The same sampler without Motion Optimization misses by far more (the controls did the
    # work; compared before finishing, which puts any pelvis on its path).
    free = pipe.generate(["a person walks forward"], [FRAMES], controls,
                         GenerationOptions(steps=10, seed=0, progress=False, optimization=None))
    raw_err = np.linalg.norm(gen.raw_joints[0, traj_mask, 0] - real[traj_mask, 0], axis=-1).mean()
    free_err = np.linalg.norm(free.raw_joints[0, traj_mask, 0] - real[traj_mask, 0], axis=-1).mean()
    assert raw_err < 30.0 and free_err > 3 * raw_err, (raw_err, free_err)
    # Finishing kept the KIT skeleton rigid, in millimetres.
    parents = np.asarray(pipe.skeleton.parents)
    child = np.flatnonzero(parents >= 0)
    bones = np.linalg.norm(gen.joints[0][:, child] - gen.joints[0][:, parents[child]], axis=-1)
    assert ((bones.max(0) - bones.min(0)) / bones.mean(0)).max() < 0.01
    assert torch.isfinite(gen.normalized).all()
