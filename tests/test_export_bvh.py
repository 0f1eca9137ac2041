"""BVH export, read back by an independent parser (bvhio from PyPI): joints within 1 cm on every frame."""

from __future__ import annotations

import numpy as np
import pytest

from ikmo.errors import NonFiniteError
from ikmo.export.bvh import bvh_text, write_bvh
from ikmo.motion_file import MotionFile
from ikmo.skeleton import HUMANML3D

from .test_export_rig import TOL_M, smooth_noise

bvhio = pytest.importorskip("bvhio", reason="the BVH round trip needs bvhio (pip install bvhio)")


def read_with_bvhio(path, names) -> tuple[np.ndarray, float]:
    """World joint positions [T, J, 3] and frame time, computed by bvhio's own forward kinematics."""
    container = bvhio.readAsBvh(str(path))
    root = bvhio.readAsHierarchy(str(path))
    by_name = {j.Name: j for j, _, _ in root.layout()}
    out = np.zeros((container.FrameCount, len(names), 3))
    for f in range(container.FrameCount):
        root.loadPose(f)
        for i, n in enumerate(names):
            p = by_name[n].PositionWorld
            out[f, i] = (p.x, p.y, p.z)
    return out, container.FrameTime


@pytest.mark.parametrize("key", ["real_joints", "variant_joints"])
def test_real_motion_round_trip(parity, tmp_path, key):
    joints = parity[key]
    path = tmp_path / "m.bvh"
    fitted = write_bvh(joints, path)
    back, frame_time = read_with_bvhio(path, HUMANML3D.joint_names)
    assert back.shape == joints.shape
    assert frame_time == pytest.approx(0.05)
    err = np.linalg.norm(back - joints, axis=-1)
    assert err.max() < TOL_M, f"max {err.max():.4f} m at frame/joint {np.unravel_index(err.argmax(), err.shape)}"
    # The file plays exactly the fitted rig (float rounding of the printed angles); the rig's
    # symmetric rest pose is what costs the few millimetres against the source.
    np.testing.assert_allclose(back, fitted.rig.joint_positions(), atol=1e-4)


def test_noisy_motion_matches_the_fitted_skeleton(parity, tmp_path, rng):
    """A generated-like motion (1 cm smooth noise): the file plays the fitted skeleton exactly; the
    distance to the source is the fit's, which is the bones' length wobble (see test_export_rig)."""
    joints = parity["real_joints"] + smooth_noise(rng, (170, 22, 3), 0.01).astype(np.float32)
    path = tmp_path / "noisy.bvh"
    fitted = write_bvh(joints, path)
    back, _ = read_with_bvhio(path, HUMANML3D.joint_names)
    np.testing.assert_allclose(back, fitted.rig.joint_positions(), atol=1e-4)
    err = np.linalg.norm(back - joints, axis=-1)
    assert err.mean() < 0.02


def test_header_offsets_and_channels(parity):
    text = bvh_text(MotionFile(joints=parity["real_joints"][:5], fps=30.0))
    lines = text.splitlines()
    assert lines[0] == "HIERARCHY"
    assert lines[1] == "ROOT pelvis"
    assert "Frames: 5" in lines
    assert "Frame Time: 0.0333333" in lines
    assert sum(line.strip().startswith(("ROOT", "JOINT")) for line in lines) == 22
    assert text.count("End Site") == 5  # head, two wrists, two feet
    assert lines[4].strip() == "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"
    motion = lines[lines.index("MOTION") + 3 :]
    assert len(motion) == 5
    assert all(len(row.split()) == 6 + 21 * 3 for row in motion)
    offsets = [list(map(float, line.split()[1:])) for line in lines if line.strip().startswith("OFFSET")]
    assert max(abs(v) for o in offsets for v in o) < 0.5  # metres
    first = list(map(float, motion[0].split()))
    np.testing.assert_allclose(first[:3], parity["real_joints"][0, 0], atol=1e-6)  # root position, metres


def test_failed_export_leaves_no_file(tmp_path):
    bad = np.zeros((3, 22, 3), np.float32)
    bad[0, 0, 0] = np.inf
    with pytest.raises(NonFiniteError):
        write_bvh(bad, tmp_path / "bad.bvh")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(("rig", "joint_map"), [("default", "ikmo"), ("smpl", "ikmo"), ("mixamo", "smpl-22"), ("ue5", "ue5")])
def test_ikmo_reads_its_own_bvh_back_for_every_rig(parity, tmp_path, rig, joint_map):
    """An exported file goes back through the converter (``ikmo data convert``, ``ikmo edit``) with
    a built-in joint map, its units and up axis measured: the joints are the file's own."""
    from ikmo.data.converter import load_joints

    joints = parity["real_joints"]
    path = tmp_path / f"{rig}.bvh"
    fitted = write_bvh(joints, path, rig=rig)
    back = load_joints(path)
    assert back.map_name == joint_map and back.fps == pytest.approx(20.0)
    np.testing.assert_allclose(back.joints, fitted.rig.joint_positions(), atol=1e-4)
