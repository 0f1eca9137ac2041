"""Bad input to ikmo.kin: each case is handled correctly or rejected with a ValueError that
names the argument and the expected shape. Nothing may crash the interpreter."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ikmo import kin
from ikmo.errors import NonFiniteError, ShapeError
from tests.kin_fixtures import random_motion


def test_wrong_last_dimension_names_the_argument_and_the_fix() -> None:
    with pytest.raises(ShapeError, match=r"features: last dimension must be 263.*n_joints=21"):
        kin.recover_joints(np.zeros((10, 251), np.float32))
    with pytest.raises(ShapeError, match="features"):
        kin.recover_joints(np.zeros((10, 100), np.float32))


def test_wrong_rank() -> None:
    with pytest.raises(ShapeError, match="features"):
        kin.recover_joints(np.zeros(263, np.float32))
    with pytest.raises(ShapeError, match="joints"):
        kin.features_from_joints(np.zeros((10, 66), np.float32))


def test_empty_sequences() -> None:
    with pytest.raises(ShapeError, match="empty"):
        kin.recover_joints(np.zeros((0, 263), np.float32))
    with pytest.raises(ShapeError, match="at least 2 frames"):
        kin.features_from_joints(np.zeros((1, 22, 3), np.float32))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_values_are_located(bad: float) -> None:
    f = np.zeros((2, 5, 263), np.float32)
    f[1, 3, 7] = bad
    with pytest.raises(NonFiniteError, match=r"features.*\[1, 3, 7\]"):
        kin.recover_joints(f)
    j = random_motion(np.random.default_rng(0), 10)
    j[4, 2, 1] = bad
    with pytest.raises(NonFiniteError, match=r"joints.*\[0, 4, 2, 1\]"):
        kin.features_from_joints(j)


def test_non_finite_in_unused_dims_is_ignored() -> None:
    f = np.zeros((4, 263), np.float32)
    f[:, 3] = 0.9
    f[2, 150] = np.nan  # a rotation dim: joint positions do not depend on it
    assert np.isfinite(kin.recover_joints(f)).all()


def test_mismatched_mask_shapes() -> None:
    rng = np.random.default_rng(0)
    joints = np.stack([random_motion(rng, 10)] * 2)
    with pytest.raises(ShapeError, match="mask"):
        kin.control_errors(joints, joints, np.ones((2, 10, 21), bool))
    with pytest.raises(ShapeError, match="pose_mask"):
        kin.pose_dist(joints, joints, np.ones((2, 9), bool))
    with pytest.raises(ShapeError, match="traj_mask"):
        kin.align_pose(joints, joints, np.ones((2, 10), bool), joints[:, :, 0], np.ones((3, 10), bool))
    z = np.zeros((2, 10, 263), np.float32)
    with pytest.raises(ShapeError, match="pose"):
        kin.guidance_loss_grad(z, np.zeros(263), np.ones(263), joints[:, :, 0], np.ones((2, 10), bool), joints[:, :, :21], np.ones((2, 10), bool))
    with pytest.raises(ShapeError, match="mean"):
        kin.guidance_loss_grad(z, np.zeros(262), np.ones(263), joints[:, :, 0], np.ones((2, 10), bool), joints, np.ones((2, 10), bool))


def test_float64_noncontiguous_and_torch_inputs_give_the_same_answer() -> None:
    rng = np.random.default_rng(1)
    f = rng.normal(0, 0.1, (3, 20, 263)).astype(np.float32)
    ref = kin.recover_joints(f)
    np.testing.assert_allclose(kin.recover_joints(f.astype(np.float64)), ref, atol=1e-6)
    wide = np.zeros((3, 40, 263), np.float32)
    wide[:, ::2] = f
    strided = wide[:, ::2]
    assert not strided.flags.c_contiguous
    np.testing.assert_array_equal(kin.recover_joints(strided), ref)
    fortran = np.asfortranarray(f)
    np.testing.assert_array_equal(kin.recover_joints(fortran), ref)
    out = kin.recover_joints(torch.from_numpy(f))
    assert isinstance(out, torch.Tensor)
    np.testing.assert_array_equal(out.numpy(), ref)
    # One sequence in, one sequence out; extra leading dims are kept.
    assert kin.recover_joints(f[0]).shape == (20, 22, 3)
    assert kin.recover_joints(f.reshape(1, 3, 20, 263)).shape == (1, 3, 20, 22, 3)


def test_gpu_tensors_are_refused_with_a_pointer() -> None:
    class FakeCuda:
        __module__ = "torch"
        device = type("D", (), {"type": "cuda"})()

        def detach(self):  # pragma: no cover - never reached
            return self

    with pytest.raises(ShapeError, match=r"ikmo\.kinematics"):
        kin.recover_joints(FakeCuda())


def test_non_numeric_input() -> None:
    with pytest.raises(ShapeError, match="features"):
        kin.recover_joints(np.array([["a"] * 263]))


def test_bad_lengths_for_skating() -> None:
    joints = np.stack([random_motion(np.random.default_rng(2), 10)] * 2)
    with pytest.raises(ShapeError, match="lengths"):
        kin.skating_ratio(joints, lengths=[10])
    with pytest.raises(ShapeError, match="lengths"):
        kin.skating_ratio(joints, lengths=[1, 10])
    assert kin.skating_ratio(joints, lengths=[5, 10]).shape == (2,)


def test_control_rows_for_an_uncontrolled_sequence_are_nan() -> None:
    joints = np.stack([random_motion(np.random.default_rng(3), 10)] * 2)
    mask = np.zeros((2, 10, 22), bool)
    mask[0, 2, 0] = True
    rows = kin.control_errors(joints, joints, mask)
    assert np.all(rows[0] == 0) and np.all(np.isnan(rows[1]))


def test_kit_needs_target_offsets_for_processing() -> None:
    with pytest.raises(ShapeError, match="target_offsets"):
        kin.features_from_joints(np.ones((5, 21, 3), np.float32))


def test_unknown_skeleton_name() -> None:
    with pytest.raises(ShapeError, match="unknown skeleton"):
        kin.skating_ratio(np.zeros((5, 22, 3), np.float32), skeleton="smplx")
