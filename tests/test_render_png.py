"""The matplotlib figure renderer: paper colours where they belong, fading ghosts, atomic PNG output."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.image import imread

from ikmo.errors import ShapeError
from ikmo.motion_file import MotionFile
from ikmo.render import GHOST_RGB, KEYFRAME_RGB, TRAJECTORY_RGB, default_frames, render_motion_png


@pytest.fixture
def motion(parity) -> MotionFile:
    joints = parity["real_joints"]
    keys = np.zeros(170, bool)
    keys[[40, 110, 169]] = True
    traj = joints[:, 0].copy()
    traj[:, 1] = 0
    return MotionFile(joints=joints, traj=traj, traj_mask=np.ones(170, bool), poses=joints, pose_mask=keys, text="a person walks and turns")


def colour_share(img: np.ndarray, rgb: tuple[float, float, float], tol: float = 0.12) -> float:
    return float((np.abs(img[..., :3] - np.asarray(rgb)).max(-1) < tol).mean())


def test_figure_has_the_paper_colours(motion, tmp_path):
    path = render_motion_png(motion, tmp_path / "fig.png", size=(640, 360))
    img = imread(path)
    assert img.shape[:2] == (360, 640)
    assert colour_share(img, KEYFRAME_RGB) > 0.002  # purple keyframes
    assert colour_share(img, TRAJECTORY_RGB) > 0.001  # green trajectory
    assert colour_share(img, (1.0, 1.0, 1.0), 0.02) > 0.5  # white paper background
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig.png"]


def test_without_keyframes_or_trajectory_there_is_no_purple_or_green(motion, tmp_path):
    plain = MotionFile(joints=motion.joints)
    img = imread(render_motion_png(plain, tmp_path / "plain.png", size=(480, 270)))
    assert colour_share(img, KEYFRAME_RGB) == 0.0
    assert colour_share(img, TRAJECTORY_RGB) == 0.0
    assert colour_share(img, GHOST_RGB, 0.25) > 0.001


def test_earlier_ghosts_are_more_transparent(motion, tmp_path):
    plain = MotionFile(joints=motion.joints)
    ink = {}
    for f in (0, 169):
        img = imread(render_motion_png(plain, tmp_path / f"{f}.png", frames=[f], size=(480, 270)))
        ink[f] = float((1.0 - img[..., :3].mean(-1)).sum())
    assert ink[0] < 0.8 * ink[169]
    solid = {}
    for f in (0, 169):
        img = imread(render_motion_png(plain, tmp_path / f"s{f}.png", frames=[f], onion=False, size=(480, 270)))
        solid[f] = float((1.0 - img[..., :3].mean(-1)).sum())
    assert solid[0] > 1.4 * ink[0]  # without onion the first frame is drawn as strongly as the others (grid and path ink is shared)


def test_default_frames(motion):
    frames = default_frames(motion)
    assert {0, 40, 110, 169} <= set(frames)
    assert len(frames) <= 16 + 3
    assert default_frames(motion, onion=False) == [40, 110, 169]
    assert default_frames(MotionFile(joints=motion.joints), onion=False) == [0, 84, 169]


def test_bad_arguments(motion, tmp_path):
    with pytest.raises(ShapeError, match="outside"):
        render_motion_png(motion, tmp_path / "x.png", frames=[170])
    with pytest.raises(ShapeError, match="frames"):
        render_motion_png(motion, tmp_path / "x.png", frames=[])
    with pytest.raises(ShapeError, match="size"):
        render_motion_png(motion, tmp_path / "x.png", size=(0, 10))
    with pytest.raises(ShapeError, match="MotionFile"):
        render_motion_png(motion.joints, tmp_path / "x.png")
    assert list(tmp_path.iterdir()) == []
