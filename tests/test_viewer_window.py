"""Smoke test of the interactive viewer: open a real window under Xvfb, draw a few frames with the
controls, save a screenshot, close. Skips (with the reason) without the binary or Xvfb."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
from matplotlib.image import imread

from ikmo import viewer
from ikmo.errors import MissingResourceError
from tests.test_viewer_render import greenish, walking_motion


@pytest.fixture(scope="module")
def binary():
    try:
        return viewer.find_viewer()
    except MissingResourceError as e:
        pytest.skip(f"the viewer binary is not built: {e}")


@pytest.fixture(scope="module")
def xvfb_run() -> str:
    path = shutil.which("xvfb-run")
    if path is None:
        pytest.skip("needs Xvfb (Debian/Ubuntu: apt-get install xvfb xauth)")
    return path


def _under_xvfb(xvfb_run: str, cmd: list[str], timeout: float = 180) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    return subprocess.run(
        [xvfb_run, "-a", "-s", "-screen 0 1024x768x24", *cmd],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        check=False,
    )


def test_window_draws_scene_and_controls(binary, xvfb_run, tmp_path):
    src = walking_motion().save(tmp_path / "walk.npz")
    shot = tmp_path / "shot.png"
    done = _under_xvfb(
        xvfb_run,
        [
            str(binary),
            "view",
            str(src),
            "--size",
            "800x500",
            "--onion",
            "--exit-after",
            "6",
            "--screenshot",
            str(shot),
        ],
    )
    assert done.returncode == 0, done.stderr
    img = imread(shot)
    assert img.shape[:2] == (500, 800)
    # The scene: the green target path and the keyframes, a faint purple while they are ahead.
    assert greenish(img).mean() > 0.001
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    assert ((b > g + 0.08) & (r > g + 0.03)).mean() > 0.001
    # The controls: egui's light panels along the left and bottom edges hold dark text.
    left = img[:400, :150, :3].mean(-1)
    assert (left < 0.4).mean() > 0.005, "no text in the side panel"


def test_two_motions_side_by_side(binary, xvfb_run, tmp_path):
    a = walking_motion().save(tmp_path / "a.npz")
    b = walking_motion(radius=0.0).save(tmp_path / "b.npz")
    shot = tmp_path / "pair.png"
    done = _under_xvfb(
        xvfb_run,
        [
            str(binary),
            "view",
            str(a),
            str(b),
            "--size",
            "900x500",
            "--exit-after",
            "4",
            "--screenshot",
            str(shot),
        ],
    )
    assert done.returncode == 0, done.stderr
    img = imread(shot)
    # Both halves of the 3D area (right of the ~210 px side panel) show a path.
    w = img.shape[1]
    mid = 215 + (w - 215) // 2
    assert greenish(img[:, 215:mid]).mean() > 0.0005
    assert greenish(img[:, mid:]).mean() > 0.0005


def test_ikmo_view_passes_options_through(binary, xvfb_run, tmp_path):
    src = walking_motion().save(tmp_path / "walk.npz")
    script = "import typer; from ikmo import viewer; app = typer.Typer(); viewer.register(app); app()"
    done = _under_xvfb(
        xvfb_run,
        [sys.executable, "-c", script, "view", str(src), "--exit-after", "2", "--size", "640x400"],
    )
    assert done.returncode == 0, done.stderr


def test_no_display_is_an_error_not_a_crash(binary, tmp_path):
    src = tmp_path / "j.npy"
    np.save(src, walking_motion().joints)
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    done = subprocess.run(
        [str(binary), "view", str(src), "--exit-after", "1"],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert done.returncode == 1
    assert "display" in done.stderr and "panicked" not in done.stderr
