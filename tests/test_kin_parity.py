"""ikmo-kin against vectors computed by the original HumanML3D/OmniControl code."""

from __future__ import annotations

import importlib
import subprocess
import sys

import numpy as np
import pytest
import torch

from ikmo import kinematics
from ikmo.skeleton import HUMANML3D


def test_backend_is_rust() -> None:
    assert kinematics.backend() == "rust"


def test_ikmo_kin_is_a_deprecated_alias() -> None:
    sys.modules.pop("ikmo.kin", None)
    with pytest.warns(DeprecationWarning, match="ikmo.kinematics"):
        kin = importlib.import_module("ikmo.kin")
    for name in kin.__all__:
        assert getattr(kin, name) is getattr(kinematics, name), name


def test_the_numpy_front_does_not_load_torch() -> None:
    """Data preparation and ``ikmo.skeleton`` use the Rust front; the twin (and torch) load on first use."""
    code = (
        "import sys, numpy as np, ikmo.kinematics as k\n"
        "k.recover_joints(np.zeros((2, 263), np.float32))\n"
        "assert 'torch' not in sys.modules, 'torch imported eagerly'\n"
        "assert k.recover_from_ric is k.torch_twin.recover_from_ric and 'torch' in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_recover_22_matches_reference(parity) -> None:
    joints = kinematics.recover_joints(parity["feats22"])
    assert joints.shape == parity["joints22"].shape
    assert np.abs(joints - parity["joints22"]).max() < 1e-4


def test_recover_21_matches_reference_in_millimetres(parity) -> None:
    joints = kinematics.recover_joints(parity["feats21"], n_joints=21)
    ref = parity["joints21"]
    assert np.abs(joints - ref).max() <= 1e-6 * np.abs(ref).max()


def test_torch_twin_matches_reference(parity) -> None:
    joints = kinematics.recover_from_ric(torch.from_numpy(parity["feats22"])).numpy()
    assert np.abs(joints - parity["joints22"]).max() < 1e-4
    joints21 = kinematics.recover_from_ric(torch.from_numpy(parity["feats21"]), "kit").numpy()
    assert np.abs(joints21 - parity["joints21"]).max() <= 1e-6 * np.abs(parity["joints21"]).max()


def test_the_field_formulation_baseline_matches_the_reference(parity) -> None:
    """``benchmarks/ric_reference.py`` (the baseline of the features→joints benchmark) computes
    what the parity vectors hold, for both skeletons."""
    from benchmarks import ric_reference

    joints = ric_reference.recover_from_ric(torch.from_numpy(parity["feats22"]), 22).numpy()
    assert np.abs(joints - parity["joints22"]).max() < 1e-4
    joints21 = ric_reference.recover_from_ric(torch.from_numpy(parity["feats21"]), 21).numpy()
    assert np.abs(joints21 - parity["joints21"]).max() <= 1e-6 * np.abs(parity["joints21"]).max()


def test_real_motion_recovers_to_its_stored_joints(shared) -> None:
    feats = np.load(shared / "reference/humanml3d/new_joint_vecs/012314.npy")
    joints = np.load(shared / "reference/humanml3d/new_joints/012314.npy")
    assert np.abs(kinematics.recover_joints(feats) - joints).max() < 1e-4


@pytest.mark.parametrize(("joints_key", "features_key"), [("real_joints", "process_real"), ("variant_joints", "process_variant")])
def test_process_file_parity(parity, joints_key: str, features_key: str) -> None:
    feats = kinematics.features_from_joints(parity[joints_key])
    ref = parity[features_key]
    assert feats.shape == ref.shape == (169, 263)
    assert np.abs(feats - ref).max() < 1e-3


def test_shipped_target_skeleton_is_012314_frame_0(parity, shared) -> None:
    np.testing.assert_allclose(HUMANML3D.target_offsets, parity["target_offsets"], atol=1e-7)
    joints = np.load(shared / "reference/humanml3d/new_joints/012314.npy")[0]
    lengths = [np.linalg.norm(joints[c] - joints[p]) for c, p in enumerate(HUMANML3D.parents) if p >= 0]
    np.testing.assert_allclose(np.linalg.norm(HUMANML3D.target_offsets[1:], axis=1), lengths, atol=1e-6)


def test_skating_ratio_matches_reference(parity) -> None:
    np.testing.assert_allclose(kinematics.skating_ratio(parity["skate_joints"]), parity["skate_ratio"], atol=1e-9)


def test_control_rows_match_reference(parity) -> None:
    rows = kinematics.control_errors(parity["skate_joints"], parity["control_hint"], parity["control_mask"])
    np.testing.assert_allclose(rows, parity["control_rows"], atol=1e-6)
