"""Keyframes from a video: N evenly spaced frames (or given timestamps), one pose each.

The poses land at the motion frames matching their video time (20 fps), so the motion keeps the
clip's timing and follows its style at the sparsity the user picks (the paper's video
experiment: 1 or 10 frames of a clip). A clip longer than the motion is squeezed linearly into
it, with a note. The camera is taken to be fixed, so the turns between frames are real: all
poses are turned by one common yaw (the first pose's) rather than each on its own.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ikmo.agents.estimators import NoPersonError, PoseEstimate, PoseEstimator
from ikmo.errors import MissingResourceError, SpecError
from ikmo.skeleton import HUMANML3D


@dataclass
class VideoKeyframes:
    """Poses read from a clip and the motion frames they belong at."""

    estimates: list[PoseEstimate]
    times: list[float]  # seconds into the clip
    frames: list[int]  # motion frames
    duration: float
    notes: list[str] = field(default_factory=list)


def _reader(path: Path) -> object:
    try:
        import imageio.v2 as iio
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise MissingResourceError("video keyframes need imageio with ffmpeg: pip install 'ikmo[vision]'") from e
    if not path.is_file():
        raise MissingResourceError(f"video {path} not found")
    try:
        return iio.get_reader(str(path), format="FFMPEG")
    except Exception as e:
        raise SpecError(f"{path}: cannot be read as a video ({e})") from None


def video_info(path: str | Path) -> tuple[float, float, int]:
    """(fps, duration in seconds, frame count) of a clip."""
    reader = _reader(Path(path))
    try:
        meta = reader.get_meta_data()  # type: ignore[attr-defined]
        fps = float(meta.get("fps") or 0)
        duration = float(meta.get("duration") or 0)
        if fps <= 0 or duration <= 0:
            raise SpecError(f"{path}: the video reports no frame rate or duration")
        count = reader.count_frames()  # type: ignore[attr-defined]
        return fps, duration, int(count)
    finally:
        reader.close()  # type: ignore[attr-defined]


def sample_times(duration: float, count: int, fps: float, n: int) -> list[float]:
    """N evenly spaced times over the clip, first and last frame included (one frame: the middle)."""
    if n < 1:
        raise SpecError(f"--video-keyframes must be at least 1, got {n}")
    if n > count:
        raise SpecError(f"the video has {count} frames; cannot take {n} keyframes from it")
    last = (count - 1) / fps
    if n == 1:
        return [last / 2]
    return [float(t) for t in np.linspace(0.0, last, n)]


def read_frames(path: str | Path, times: Sequence[float]) -> Iterator[tuple[float, np.ndarray]]:
    """The RGB frames nearest to ``times`` (seconds)."""
    path = Path(path)
    fps, _duration, count = video_info(path)
    reader = _reader(path)
    try:
        for t in times:
            index = min(max(round(t * fps), 0), count - 1)
            yield index / fps, np.asarray(reader.get_data(index))  # type: ignore[attr-defined]
    finally:
        reader.close()  # type: ignore[attr-defined]


def video_keyframes(
    path: str | Path,
    *,
    n: int | None = None,
    times: Sequence[float] | None = None,
    length: int,
    estimator: PoseEstimator | None = None,
    fps: float = HUMANML3D.fps,
    progress: bool = True,
) -> VideoKeyframes:
    """Estimate a pose at N evenly spaced frames (or at ``times``) and place them in a ``length``-frame motion."""
    from tqdm import tqdm

    path = Path(path)
    vfps, duration, count = video_info(path)
    if times is None:
        if n is None:
            raise SpecError("give --video-keyframes N or timestamps")
        times = sample_times(duration, count, vfps, n)
    else:
        bad = [t for t in times if not 0 <= t <= duration]
        if bad:
            raise SpecError(f"{path}: timestamps {bad} are outside the clip (0–{duration:.2f} s)")
    if estimator is None:
        from ikmo.agents.estimators import default_estimator

        estimator = default_estimator()
    notes: list[str] = []
    span = (length - 1) / fps
    scale = 1.0
    last = max(times) if times else 0.0
    if last > span:
        scale = span / last
        notes.append(f"{path.name}: the sampled part of the clip ({last:.1f} s) is longer than the motion ({span:.1f} s); squeezed it by {scale:.2f}")
    estimates, used_times = [], []
    for t, rgb in tqdm(read_frames(path, times), total=len(times), desc="poses from video", disable=not progress):
        try:
            est = estimator.estimate(rgb, source=f"{path}#t={t:.2f}s")
        except NoPersonError:
            notes.append(f"{path.name}: no person at {t:.2f} s; skipped that frame")
            continue
        estimates.append(est)
        used_times.append(t)
    if not estimates:
        raise NoPersonError(f"{path}: no person found in any of the {len(times)} sampled frames")
    frames = [min(round(t * scale * fps), length - 1) for t in used_times]
    for a in range(1, len(frames)):  # two samples closer than a motion frame: keep them apart
        frames[a] = max(frames[a], frames[a - 1] + 1)
    if frames[-1] >= length:
        raise SpecError(f"{len(frames)} video keyframes do not fit in a {length}-frame motion")
    # One common turn for all poses (a fixed camera keeps the turns between frames).
    yaw0 = estimates[0].facing
    from ikmo.agents.geometry import rot_y

    for est in estimates:
        p = est.pose.astype(np.float64)
        est.pose = ((p - p[0]) @ rot_y(-yaw0).T + p[0]).astype(np.float32)
    return VideoKeyframes(estimates=estimates, times=used_times, frames=frames, duration=duration, notes=notes)
