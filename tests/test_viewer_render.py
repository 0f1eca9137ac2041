"""``ikmo render`` and :func:`ikmo.viewer.render_png` through the Rust viewer binary.

The motions are made here (a procedural walk of the HumanML3D target skeleton), so nothing
needs the shared folder. Tests that run the binary skip, saying how to build it, when it is
not built.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import typer
from matplotlib.image import imread
from typer.testing import CliRunner

from ikmo import viewer
from ikmo.errors import DataError, MissingResourceError
from ikmo.motion_file import MotionFile
from ikmo.skeleton import HUMANML3D

# The viewer's palette (crates/ikmo-viewer/src/scene.rs), as 0..1 sRGB.
PURPLE = np.array([142, 92, 216]) / 255
GREEN = np.array([40, 190, 70]) / 255


def _rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def walking_joints(frames: int = 80, radius: float = 2.5) -> np.ndarray:
    """A walk ``[T, 22, 3]`` (metres) along an arc of ``radius`` (0: straight), feet on the floor."""
    offsets = HUMANML3D.target_offsets.astype(np.float64)
    rest = np.zeros((22, 3))
    for j, p in enumerate(HUMANML3D.parents):
        if p >= 0:
            rest[j] = rest[p] + offsets[j]
    rest[15] = rest[12] + np.array([0.0, 0.95, 0.3]) / np.linalg.norm([0.0, 0.95, 0.3]) * np.linalg.norm(
        offsets[15]
    )
    out = np.zeros((frames, 22, 3))
    for t in range(frames):
        phase = t / 20 * 2 * np.pi * 0.9
        j = rest.copy()

        def turn(chain: list[int], pivot: int, r: np.ndarray, j: np.ndarray = j) -> None:
            j[chain] = j[pivot] + (j[chain] - j[pivot]) @ r.T

        swing = 0.45 * np.sin(phase)
        turn([18, 20], 16, _rot_x(swing))
        turn([19, 21], 17, _rot_x(-swing))
        for hip, knee, ankle, foot, side in ((1, 4, 7, 10, 1.0), (2, 5, 8, 11, -1.0)):
            turn([knee, ankle, foot], hip, _rot_x(-0.45 * side * np.sin(phase)))
            turn([ankle, foot], knee, _rot_x(0.6 * (0.5 + 0.5 * np.sin(phase * side + 1.2))))
        s = t * 1.1 / 20
        if radius > 0:
            th = s / radius
            pos, heading = np.array([radius * np.sin(th), 0, radius * (1 - np.cos(th))]), th
        else:
            pos, heading = np.array([0.0, 0.0, s]), 0.0
        out[t] = pos + j @ _rot_y(heading).T + [0, 0.02 * np.cos(2 * phase), 0]
    out[..., 1] -= out[..., 1].min()
    return out.astype(np.float32)


def walking_motion(frames: int = 80, radius: float = 2.5, keys: tuple[int, ...] = (30, 79)) -> MotionFile:
    """The walk with a trajectory target on every frame and keyframe poses at ``keys``."""
    joints = walking_joints(frames, radius)
    traj = joints[:, 0].copy()
    pose_mask = np.zeros(frames, bool)
    pose_mask[list(keys)] = True
    return MotionFile(
        joints=joints,
        traj=traj,
        traj_mask=np.ones(frames, bool),
        poses=joints,
        pose_mask=pose_mask,
        text="a person walks along a curve",
    )


@pytest.fixture(scope="module")
def binary() -> Path:
    try:
        return viewer.find_viewer()
    except MissingResourceError as e:
        pytest.skip(f"the viewer binary is not built: {e}")


def share(img: np.ndarray, rgb: np.ndarray, tol: float = 0.1) -> float:
    """Fraction of pixels within ``tol`` of ``rgb`` (hue-preserving lighting moves colours, so loose)."""
    return float((np.abs(img[..., :3] - rgb).max(-1) < tol).mean())


def greenish(img: np.ndarray) -> np.ndarray:
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return (g > r + 0.2) & (g > b + 0.2)


def purplish(img: np.ndarray) -> np.ndarray:
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return (b > g + 0.2) & (r > g + 0.08)


def test_figure_shows_keyframes_purple_and_the_path_green(binary, tmp_path):
    src = walking_motion().save(tmp_path / "walk.npz")
    out = viewer.render_png(src, tmp_path / "fig.png", size=(480, 270), onion=True, ghosts=8)
    img = imread(out)
    assert img.shape[:2] == (270, 480)
    assert purplish(img).mean() > 0.004
    assert greenish(img).mean() > 0.002
    assert share(img, GREEN, 0.15) > 0.001
    # The light background dominates, and only the figure was written (no temporary files).
    assert (img[..., :3].min(-1) > 0.8).mean() > 0.6
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig.png", "walk.npz"]


def test_plain_joints_have_neither_purple_nor_green(binary, tmp_path):
    src = tmp_path / "joints.npy"
    np.save(src, walking_joints(60, 0.0))
    img = imread(viewer.render_png(src, tmp_path / "plain.png", size=(320, 180), onion=True))
    assert purplish(img).mean() == 0.0
    assert greenish(img).mean() == 0.0
    # Grey ghosts are there.
    grey = (np.abs(img[..., 0] - img[..., 2]) < 0.06) & (img[..., :3].mean(-1) < 0.75)
    assert grey.mean() > 0.005


def test_options_change_the_picture(binary, tmp_path):
    src = walking_motion().save(tmp_path / "walk.npz")
    base = imread(viewer.render_png(src, tmp_path / "a.png", size=(320, 180), onion=True))
    no_path = imread(
        viewer.render_png(
            src, tmp_path / "b.png", size=(320, 180), onion=True, trajectory=False, root_path=False
        )
    )
    assert greenish(base).mean() > 0.0 and greenish(no_path).mean() == 0.0
    pair = imread(
        viewer.render_png(src, tmp_path / "c.png", second=src, size=(400, 160), labels=("ours", "baseline"))
    )
    assert pair.shape[:2] == (160, 400)


def test_bad_input_raises_data_error_naming_the_file(binary, tmp_path):
    bad = tmp_path / "bad.npz"
    np.savez(bad, joints=np.zeros((5, 24, 3), np.float32))
    with pytest.raises(DataError, match=r"bad\.npz.*24 joints"):
        viewer.render_png(bad, tmp_path / "x.png")
    with pytest.raises(DataError, match=r"--frames"):
        viewer.render_png(walking_motion().save(tmp_path / "w.npz"), tmp_path / "x.png", frames="500")
    assert not (tmp_path / "x.png").exists()


def test_missing_binary_says_how_to_build_it(tmp_path, monkeypatch):
    monkeypatch.setenv("IKMO_VIEWER", str(tmp_path / "nope"))
    with pytest.raises(MissingResourceError, match="IKMO_VIEWER"):
        viewer.find_viewer()
    monkeypatch.delenv("IKMO_VIEWER")
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.setattr(viewer, "_repo_root", lambda: tmp_path)
    with pytest.raises(MissingResourceError, match=r"cargo build --release -p ikmo-viewer"):
        viewer.find_viewer()


def test_find_viewer_prefers_the_environment(tmp_path, monkeypatch):
    fake = tmp_path / "ikmo-viewer"
    fake.write_text("#!/bin/sh\nexit 0\n")
    fake.chmod(0o755)
    monkeypatch.setenv("IKMO_VIEWER", str(fake))
    assert viewer.find_viewer() == fake


def test_ikmo_render_command_passes_options_through(binary, tmp_path):
    src = walking_motion().save(tmp_path / "walk.npz")
    app = typer.Typer()
    viewer.register(app)
    out = tmp_path / "cli.png"
    result = CliRunner().invoke(
        app, ["render", str(src), "-o", str(out), "--onion", "--ghosts", "4", "--size", "256x144", "--quiet"]
    )
    assert result.exit_code == 0, result.output
    assert imread(out).shape[:2] == (144, 256)
    bad = CliRunner().invoke(app, ["render", str(tmp_path / "missing.npz"), "-o", str(out)])
    assert bad.exit_code == 2


@pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="needs ffmpeg (apt-get install ffmpeg)")
def test_video(binary, tmp_path):
    src = walking_motion(frames=20, keys=(10,)).save(tmp_path / "walk.npz")
    out = viewer.render_video(src, tmp_path / "walk.mp4", size=(160, 96), onion=True)
    data = out.read_bytes()
    assert data[4:8] == b"ftyp"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["walk.mp4", "walk.npz"]
