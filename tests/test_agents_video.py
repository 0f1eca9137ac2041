"""Keyframes from a video. The clip is written here (imageio + ffmpeg) from a registry package's
photo: 2 s of the man in the beige coat, then 2 s of his mirror image, then 2 s of an empty
street, so the sampled poses, their order and the no-person frames are known."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.vision
pytest.importorskip("mediapipe", reason="needs mediapipe (pip install 'ikmo[vision]')")
pytest.importorskip("imageio_ffmpeg", reason="needs imageio-ffmpeg (pip install 'ikmo[vision]')")

from PIL import Image  # noqa: E402

from ikmo.agents import geometry as g  # noqa: E402
from ikmo.agents.video import sample_times, video_keyframes  # noqa: E402


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    import imageio.v2 as iio

    spec = importlib.util.find_spec("ultralytics")
    if spec is None or not spec.submodule_search_locations:
        pytest.skip("needs the ultralytics package for its sample image")
    bus = Image.open(Path(next(iter(spec.submodule_search_locations))) / "assets" / "bus.jpg").convert("RGB")
    person = np.asarray(bus.crop((0, 380, 272, 932)))
    empty = np.full_like(person, 120)
    path = tmp_path_factory.mktemp("video") / "clip.mp4"
    with iio.get_writer(path, fps=10, codec="libx264", quality=8, macro_block_size=8) as w:
        for frame in [person] * 20 + [person[:, ::-1]] * 20 + [empty] * 20:
            w.append_data(frame)
    return path


def test_sample_times() -> None:
    assert sample_times(6.0, 60, 10.0, 3) == pytest.approx([0.0, 2.95, 5.9])
    assert sample_times(6.0, 60, 10.0, 1) == pytest.approx([2.95])


def test_video_keyframes_follow_the_clip(clip: Path) -> None:
    vk = video_keyframes(clip, times=[0.5, 1.5, 2.5, 3.5, 4.5], length=196, progress=False)
    assert vk.frames == [10, 30, 50, 70]  # the 4.5 s frame shows nobody: skipped, and said so
    assert any("no person at 4.50 s" in n for n in vk.notes)
    a, b, c, _ = (e.pose.astype(np.float64) for e in vk.estimates)
    assert np.linalg.norm(a - b, axis=1).mean() < 0.02  # same picture, same pose
    assert np.linalg.norm(g.mirror_pose(a) - c, axis=1).mean() < 0.12  # the mirrored half
    assert abs(g.facing_yaw(a)) < 1e-3  # one common turn: the first pose faces +Z ...
    assert abs(g.facing_yaw(b)) < 0.05  # ... the same picture again faces the same way ...
    assert abs(g.facing_yaw(c)) > 0.3  # ... and the mirrored person, who faces the other way, keeps that turn


def test_cli_video_keyframes(clip: Path, tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from ikmo.cli import app
    from ikmo.spec import MotionSpec

    out = tmp_path / "spec.json"
    res = CliRunner().invoke(app, ["plan", "--text", "a person dances", "--video", str(clip), "--video-keyframes", "3", "-o", str(out)])
    assert res.exit_code == 0, res.output
    spec = MotionSpec.load(out)
    assert [k.frame for k in spec.keyframes] == [0, 60]  # 0 s and 3.0 s (the frame nearest 2.95 s); the empty 5.9 s frame is skipped
    assert all("#t=" in (k.source or "") for k in spec.keyframes)
