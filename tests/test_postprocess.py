"""Foot clean-up: planted feet stop sliding, bones keep their lengths, the pelvis never moves."""

from __future__ import annotations

import numpy as np

from ikmo import kinematics
from ikmo.postprocess import contact_segments, fix_foot_skating, two_bone_ik
from tests.kin_fixtures import random_motion


def test_contact_segments() -> None:
    on = np.array([0, 1, 1, 0, 1, 0, 1, 1, 1], bool)
    assert contact_segments(on, min_frames=2) == [(1, 3), (6, 9)]


def test_two_bone_ik_reaches_and_keeps_lengths() -> None:
    hip, knee, ankle = np.array([0.1, 0.9, 0.0]), np.array([0.1, 0.5, 0.05]), np.array([0.1, 0.1, 0.0])
    target = np.array([0.2, 0.15, 0.15])
    k2, a2 = two_bone_ik(hip, knee, ankle, target)
    np.testing.assert_allclose(a2, target, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(k2 - hip), np.linalg.norm(knee - hip), atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(a2 - k2), np.linalg.norm(ankle - knee), atol=1e-9)
    assert k2[2] > hip[2] - 0.05  # the knee keeps bending forward, as it did


def test_a_sliding_planted_foot_is_pinned() -> None:
    joints = random_motion(np.random.default_rng(0), 60, walk=0.0)
    joints[..., 1] -= joints[..., 1].min()  # on the floor
    slide = np.linspace(0, 0.3, 60)  # the left foot slides 30 cm while planted
    joints[:, [7, 10], 0] += slide[:, None]
    fixed = fix_foot_skating(joints)
    np.testing.assert_array_equal(fixed[:, 0], joints[:, 0])  # the pelvis path is untouched
    planted = joints[:, 10, 1] < 0.05
    drift = np.linalg.norm(np.diff(fixed[planted][:, 7, [0, 2]], axis=0), axis=-1)
    assert drift.max() < np.linalg.norm(np.diff(joints[planted][:, 7, [0, 2]], axis=0), axis=-1).max()
    for a, b in ((1, 4), (4, 7)):
        np.testing.assert_allclose(np.linalg.norm(fixed[:, a] - fixed[:, b], axis=-1), np.linalg.norm(joints[:, a] - joints[:, b], axis=-1), atol=1e-5)
    assert kinematics.skating_ratio(fixed) <= kinematics.skating_ratio(joints)


def test_a_foot_left_behind_by_the_pelvis_is_not_lifted() -> None:
    """A contact segment during which the pelvis walks 1.5 m away: pinning the foot fully
    would stretch the leg toward the anchor and lift the foot; it must stay on the ground."""
    joints = random_motion(np.random.default_rng(1), 60, walk=0.0)
    joints[..., 1] -= joints[..., 1].min()
    joints[:, :, 0] += np.linspace(0, 1.5, 60)[:, None]  # the whole body glides, feet planted
    contacts = np.ones((60, 4), np.float32)  # the model says: in contact all along
    fixed = fix_foot_skating(joints, contacts)
    np.testing.assert_array_equal(fixed[:, 0], joints[:, 0])
    lift = fixed[:, [7, 8, 10, 11], 1] - joints[:, [7, 8, 10, 11], 1]
    assert lift.max() < 1e-3, lift.max()
    for a, b in ((1, 4), (4, 7), (2, 5), (5, 8)):
        np.testing.assert_allclose(np.linalg.norm(fixed[:, a] - fixed[:, b], axis=-1), np.linalg.norm(joints[:, a] - joints[:, b], axis=-1), atol=1e-5)
