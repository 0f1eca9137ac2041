"""The viewer as users install it (``pip install . ./crates/ikmo-viewer``): the binary comes
from the environment's ``bin/`` on ``PATH``, with no ``IKMO_VIEWER`` and no cargo target folder;
``ikmo generate --png`` draws with it and says so, and ``ikmo view`` opens a window."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from ikmo.motion_file import MotionFile
from tests.test_viewer_render import walking_motion

BIN = Path(sys.executable).parent  # the environment's scripts folder, where pip puts the binary


@pytest.fixture(scope="module")
def installed() -> Path:
    found = shutil.which("ikmo-viewer", path=str(BIN))
    if found is None:
        pytest.skip(f"ikmo-viewer is not installed in {BIN} (pip install ./crates/ikmo-viewer; .ci/run does)")
    return Path(found)


def _user_env(tmp_path: Path) -> dict[str, str]:
    """The environment of a user's shell: the venv on PATH, no viewer override, no checkout cwd."""
    env = {k: v for k, v in os.environ.items() if k != "IKMO_VIEWER"}
    env["PATH"] = f"{BIN}{os.pathsep}/usr/bin{os.pathsep}/bin"
    return env


def test_the_wheel_puts_the_binary_on_path(installed) -> None:
    assert installed.parent == BIN
    info = subprocess.run([str(installed), "--help"], capture_output=True, text=True, timeout=60)
    assert info.returncode == 0 and "render" in info.stdout


def test_generate_png_draws_with_the_installed_viewer(installed, tmp_path) -> None:
    ikmo = shutil.which("ikmo", path=str(BIN))
    assert ikmo is not None
    proc = subprocess.run(
        [ikmo, "generate", "--text", "a person walks forward", "--trajectory", "line:length=2", "--length", "60",
         "--steps", "4", "-o", str(tmp_path / "m.npz"), "--png", str(tmp_path / "m.png")],
        capture_output=True, text=True, timeout=600, env=_user_env(tmp_path), cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "pictures drawn by ikmo-viewer" in proc.stderr, proc.stderr[-1000:]  # CI has lavapipe: never matplotlib here
    assert (tmp_path / "m.png").stat().st_size > 5000


def test_ikmo_view_opens_a_window(installed, tmp_path) -> None:
    xvfb = shutil.which("xvfb-run")
    if xvfb is None:
        pytest.skip("needs Xvfb (apt-get install xvfb xauth)")
    src = walking_motion().save(tmp_path / "walk.npz")
    ikmo = shutil.which("ikmo", path=str(BIN))
    env = {k: v for k, v in _user_env(tmp_path).items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    proc = subprocess.run(
        [xvfb, "-a", "-s", "-screen 0 1024x768x24", str(ikmo), "view", str(src), "--exit-after", "4",
         "--screenshot", str(tmp_path / "shot.png")],
        capture_output=True, text=True, timeout=300, env=env, cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (tmp_path / "shot.png").stat().st_size > 5000
    assert MotionFile.load(src).frames > 0
