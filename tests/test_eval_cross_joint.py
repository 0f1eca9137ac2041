"""OmniControl's cross-joint protocol (``ikmo eval cross-joint``): the controls it builds, and a
small run of the shipped model on the prepared corpus (skipped where either is absent)."""

from __future__ import annotations

import numpy as np
import pytest

from ikmo.eval.cross_joint import RANDOM_PAIR, CrossJointProtocol, joint_controls, markdown, setting_joints
from ikmo.skeleton import HUMANML3D


def test_a_joint_goes_in_as_a_world_path_and_the_pelvis_as_the_trajectory() -> None:
    rng = np.random.default_rng(0)
    real = rng.normal(size=(2, 50, 22, 3)).astype(np.float32)
    lengths = [50, 30]
    joints = [[0, 20], [21]]
    controls, mask = joint_controls(real, lengths, joints, "5", [np.random.default_rng(i) for i in range(2)])
    assert mask[0].any(axis=0).nonzero()[0].tolist() == [0, 20] and mask[1].any(axis=0).nonzero()[0].tolist() == [21]
    assert mask[0, :, 0].sum() == 5 and (mask[0, :, 0] == mask[0, :, 20]).all()  # a pair shares its frames
    assert not mask[1, 30:].any()  # frames inside each motion's length
    assert (controls.traj_mask.numpy() == mask[:, :, 0]).all()
    assert not controls.world_path_mask[..., 0].any() and (controls.world_path_mask[..., 1:].numpy() == mask[..., 1:]).all()
    np.testing.assert_array_equal(controls.world_path[1][mask[1]].numpy(), real[1][mask[1]])
    np.testing.assert_array_equal(controls.traj[0][mask[0, :, 0]].numpy(), real[0, mask[0, :, 0], 0])
    assert not controls.pose_mask.any()  # no keyframes: text and the joint only
    pair = setting_joints(RANDOM_PAIR, HUMANML3D, np.random.default_rng(3))
    assert len(set(pair)) == 2 and all(0 <= j < 22 for j in pair)
    with pytest.raises(ValueError, match="unknown"):
        CrossJointProtocol(settings=("left_elbow_tip",))


@pytest.mark.slow
def test_a_small_cross_joint_run_meets_the_joints_and_resumes(tmp_path) -> None:
    from ikmo.errors import MissingResourceError
    from ikmo.eval.cross_joint import evaluate_cross_joint
    from ikmo.eval.evaluator import find_evaluator
    from ikmo.paths import cache_dir
    from ikmo.pipeline import default_checkpoint_path

    data = cache_dir() / "data" / "open+bandai2"
    if not (data / "test.txt").is_file() or not (default_checkpoint_path() / "config.json").is_file():
        pytest.skip("needs the prepared corpus (ikmo data prepare) and the shipped model")
    try:
        find_evaluator(data)
    except MissingResourceError as e:
        pytest.skip(f"needs an evaluator for {data}: {e}")
    proto = CrossJointProtocol(motions=3, settings=("left_wrist", RANDOM_PAIR), levels=("2", "25%"), steps=5, bootstrap=50,
                               bootstrap_sets=20)
    res = evaluate_cross_joint(None, data, proto, work_dir=tmp_path, progress=False)
    rows = {r["setting"]: r for r in res["rows"]}
    assert list(rows) == ["real", "left_wrist", RANDOM_PAIR]
    wrist = rows["left_wrist"]["metrics"]
    assert wrist["avg_err"]["mean"] < 0.02 and wrist["loc_err_50"]["mean"] == 0.0  # the file's wrist is on its targets
    assert np.isfinite(wrist["avg_err"]["ci95"]) and np.isfinite(wrist["fid"]["ci95"])
    assert set(rows["left_wrist"]["levels"]) == {"2", "25%"}
    again = evaluate_cross_joint(None, data, proto, work_dir=tmp_path, progress=False)  # every cell from its shard
    assert again["rows"] == res["rows"]
    text = markdown(res)
    assert "| Left wrist |" in text and "| Random pair |" in text and "Avg.err. (m) per level" in text
