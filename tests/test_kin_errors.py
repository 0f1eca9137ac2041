"""Bad input to ikmo.kinematics: each case is handled correctly or rejected with a ValueError that
names the argument and the expected shape. Nothing may crash the interpreter."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from ikmo import _kin, kinematics
from ikmo.errors import (
    DegenerateError,
    IkmoError,
    NonFiniteError,
    ShapeError,
    SkeletonError,
    TooShortError,
    translate_kin_error,
)
from tests.kin_fixtures import random_motion


def test_wrong_last_dimension_names_the_argument_and_the_fix() -> None:
    with pytest.raises(ShapeError, match=r"features: last dimension must be 263.*n_joints=21"):
        kinematics.recover_joints(np.zeros((10, 251), np.float32))
    with pytest.raises(ShapeError, match="features"):
        kinematics.recover_joints(np.zeros((10, 100), np.float32))


def test_wrong_rank() -> None:
    with pytest.raises(ShapeError, match="features"):
        kinematics.recover_joints(np.zeros(263, np.float32))
    with pytest.raises(ShapeError, match="joints"):
        kinematics.features_from_joints(np.zeros((10, 66), np.float32))


def test_empty_sequences() -> None:
    with pytest.raises(ShapeError, match="empty"):
        kinematics.recover_joints(np.zeros((0, 263), np.float32))
    with pytest.raises(ShapeError, match="at least 2 frames"):
        kinematics.features_from_joints(np.zeros((1, 22, 3), np.float32))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_values_are_located(bad: float) -> None:
    f = np.zeros((2, 5, 263), np.float32)
    f[1, 3, 7] = bad
    with pytest.raises(NonFiniteError, match=r"features.*\[1, 3, 7\]"):
        kinematics.recover_joints(f)
    j = random_motion(np.random.default_rng(0), 10)
    j[4, 2, 1] = bad
    with pytest.raises(NonFiniteError, match=r"joints.*\[0, 4, 2, 1\]"):
        kinematics.features_from_joints(j)


def test_non_finite_in_unused_dims_is_ignored() -> None:
    f = np.zeros((4, 263), np.float32)
    f[:, 3] = 0.9
    f[2, 150] = np.nan  # a rotation dim: joint positions do not depend on it
    assert np.isfinite(kinematics.recover_joints(f)).all()


def test_mismatched_mask_shapes() -> None:
    rng = np.random.default_rng(0)
    joints = np.stack([random_motion(rng, 10)] * 2)
    with pytest.raises(ShapeError, match="mask"):
        kinematics.control_errors(joints, joints, np.ones((2, 10, 21), bool))
    with pytest.raises(ShapeError, match="pose_mask"):
        kinematics.pose_dist(joints, joints, np.ones((2, 9), bool))
    with pytest.raises(ShapeError, match="traj_mask"):
        kinematics.align_pose(joints, joints, np.ones((2, 10), bool), joints[:, :, 0], np.ones((3, 10), bool))
    z = np.zeros((2, 10, 263), np.float32)
    with pytest.raises(ShapeError, match="pose"):
        kinematics.guidance_loss_grad(z, np.zeros(263), np.ones(263), joints[:, :, 0], np.ones((2, 10), bool), joints[:, :, :21], np.ones((2, 10), bool))
    with pytest.raises(ShapeError, match="mean"):
        kinematics.guidance_loss_grad(z, np.zeros(262), np.ones(263), joints[:, :, 0], np.ones((2, 10), bool), joints, np.ones((2, 10), bool))


def test_float64_noncontiguous_and_torch_inputs_give_the_same_answer() -> None:
    rng = np.random.default_rng(1)
    f = rng.normal(0, 0.1, (3, 20, 263)).astype(np.float32)
    ref = kinematics.recover_joints(f)
    np.testing.assert_allclose(kinematics.recover_joints(f.astype(np.float64)), ref, atol=1e-6)
    wide = np.zeros((3, 40, 263), np.float32)
    wide[:, ::2] = f
    strided = wide[:, ::2]
    assert not strided.flags.c_contiguous
    np.testing.assert_array_equal(kinematics.recover_joints(strided), ref)
    fortran = np.asfortranarray(f)
    np.testing.assert_array_equal(kinematics.recover_joints(fortran), ref)
    out = kinematics.recover_joints(torch.from_numpy(f))
    assert isinstance(out, torch.Tensor)
    np.testing.assert_array_equal(out.numpy(), ref)
    # One sequence in, one sequence out; extra leading dims are kept.
    assert kinematics.recover_joints(f[0]).shape == (20, 22, 3)
    assert kinematics.recover_joints(f.reshape(1, 3, 20, 263)).shape == (1, 3, 20, 22, 3)


def test_gpu_tensors_are_refused_with_a_pointer() -> None:
    class FakeCuda:
        __module__ = "torch"
        device = type("D", (), {"type": "cuda"})()

        def detach(self):  # pragma: no cover - never reached
            return self

    with pytest.raises(ShapeError, match=r"ikmo\.kinematics"):
        kinematics.recover_joints(FakeCuda())


def test_non_numeric_input() -> None:
    with pytest.raises(ShapeError, match="features"):
        kinematics.recover_joints(np.array([["a"] * 263]))


def test_bad_lengths_for_skating() -> None:
    joints = np.stack([random_motion(np.random.default_rng(2), 10)] * 2)
    with pytest.raises(ShapeError, match="lengths"):
        kinematics.skating_ratio(joints, lengths=[10])
    with pytest.raises(ShapeError, match="lengths"):
        kinematics.skating_ratio(joints, lengths=[1, 10])
    assert kinematics.skating_ratio(joints, lengths=[5, 10]).shape == (2,)


def test_control_rows_for_an_uncontrolled_sequence_are_nan() -> None:
    joints = np.stack([random_motion(np.random.default_rng(3), 10)] * 2)
    mask = np.zeros((2, 10, 22), bool)
    mask[0, 2, 0] = True
    rows = kinematics.control_errors(joints, joints, mask)
    assert np.all(rows[0] == 0) and np.all(np.isnan(rows[1]))


def test_kit_needs_target_offsets_for_processing() -> None:
    with pytest.raises(ShapeError, match="target_offsets"):
        kinematics.features_from_joints(np.ones((5, 21, 3), np.float32))


def test_unknown_skeleton_name() -> None:
    with pytest.raises(ShapeError, match="unknown skeleton"):
        kinematics.skating_ratio(np.zeros((5, 22, 3), np.float32), skeleton="smplx")


# --- The kernel's error classes: one per KinError variant, translated by class -------------


def _joints(frames: int = 10, batch: int = 1) -> np.ndarray:
    rng = np.random.default_rng(5)
    return np.stack([random_motion(rng, frames) for _ in range(batch)]).astype(np.float32)


def _nan_features() -> None:
    f = np.zeros((1, 4, 263), np.float32)
    f[0, 2, 5] = np.nan
    _kin.recover_joints(f, "humanml3d")


def _wrong_width() -> None:
    _kin.recover_joints(np.zeros((1, 4, 100), np.float32), "humanml3d")


def _mismatched_mask() -> None:
    j = _joints(10, 2)
    _kin.pose_dist(j, j, np.ones((2, 9), bool), "humanml3d")


def _one_frame() -> None:
    _kin.features_from_joints(_joints(1), "humanml3d")


def _unknown_skeleton() -> None:
    _kin.skeleton_table("smplx")


def _coincident_leg_joints() -> None:
    _kin.features_from_joints(np.zeros((1, 5, 22, 3), np.float32), "humanml3d")


# Each KinError variant (crates/ikmo-kin/src/error.rs), a call that raises it for real, the
# `_kin` class it must arrive as, the ikmo class it translates to and a piece of its message.
KIN_CASES = [
    ("Shape", _wrong_width, "KinShapeError", ShapeError, "features"),
    ("Mismatch", _mismatched_mask, "KinMismatchError", ShapeError, "pose_mask"),
    ("NonFinite", _nan_features, "KinNonFiniteError", NonFiniteError, r"\[0, 2, 5\]"),
    ("TooShort", _one_frame, "KinTooShortError", TooShortError, "at least 2 frames"),
    ("UnknownSkeleton", _unknown_skeleton, "KinUnknownSkeletonError", SkeletonError, "smplx"),
    ("Degenerate", _coincident_leg_joints, "KinDegenerateError", DegenerateError, "lower-leg"),
]

RUST_ERROR_RS = Path(__file__).parents[1] / "crates/ikmo-kin/src/error.rs"


@pytest.mark.parametrize(("variant", "trigger", "kin_class", "ikmo_class", "message"), KIN_CASES, ids=[c[0] for c in KIN_CASES])
def test_each_kernel_error_has_its_class_and_translation(variant, trigger, kin_class, ikmo_class, message) -> None:
    with pytest.raises(ValueError) as info:
        trigger()
    error = info.value
    assert type(error) is getattr(_kin, kin_class), f"{variant}: got {type(error).__name__}: {error}"
    assert isinstance(error, _kin.KinError) and isinstance(error, ValueError)
    assert type(error).__module__ == "ikmo._kin"
    translated = translate_kin_error(error)
    assert type(translated) is ikmo_class
    assert isinstance(translated, ValueError) and isinstance(translated, IkmoError)
    assert str(translated) == str(error)
    assert re.search(message, str(translated)), str(translated)


def test_every_kin_error_variant_is_covered_and_exported() -> None:
    """The variants are read from the Rust source, so adding one without a class (and a case
    above) fails here; every case above is triggered for real by the test before."""
    import re

    source = RUST_ERROR_RS.read_text()
    enum = source[source.index("pub enum KinError") :]
    enum = enum[: enum.index("\n}")]
    variants = re.findall(r"^    ([A-Z]\w*)\b", enum, flags=re.M)
    assert variants == [c[0] for c in KIN_CASES]
    exported = sorted(n for n in dir(_kin) if isinstance(getattr(_kin, n), type) and issubclass(getattr(_kin, n), BaseException))
    assert exported == sorted(["KinError", *(c[2] for c in KIN_CASES)])
    assert all(issubclass(getattr(_kin, c[2]), _kin.KinError) for c in KIN_CASES)
    assert issubclass(_kin.KinError, ValueError)
    # Distinct classes: a translation by class cannot confuse two variants.
    assert len({getattr(_kin, c[2]) for c in KIN_CASES}) == len(KIN_CASES)


def test_translation_of_other_errors() -> None:
    already = NonFiniteError("x: non-finite")
    assert translate_kin_error(already) is already
    other = translate_kin_error(ValueError("plain"))
    assert type(other) is ShapeError and str(other) == "plain"
    base = translate_kin_error(_kin.KinError("base"))
    assert type(base) is ShapeError


def test_errors_module_is_cheap_and_works_without_the_extension() -> None:
    eager = "import sys, ikmo.errors; assert 'ikmo._kin' not in sys.modules, 'imported eagerly'"
    subprocess.run([sys.executable, "-c", eager], check=True)
    # `sys.modules[name] = None` makes importing it fail as a missing extension does.
    missing = (
        "import sys; sys.modules['ikmo._kin'] = None\n"
        "from ikmo.errors import ShapeError, translate_kin_error\n"
        "assert type(translate_kin_error(ValueError('x'))) is ShapeError"
    )
    subprocess.run([sys.executable, "-c", missing], check=True)
