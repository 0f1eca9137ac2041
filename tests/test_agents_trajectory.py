"""Trajectory Planning Agent: shapes, timing, joins and the inline grammar."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ikmo.agents import trajectory as T
from ikmo.agents.geometry import standing_pelvis_height
from ikmo.errors import SpecError

FPS = 20.0


def _segment_frames(path: T.PlannedPath, k: int) -> np.ndarray:
    """Frames strictly inside segment k (so both neighbours are in it too)."""
    t0 = sum(path.durations[:k])
    t1 = t0 + path.durations[k]
    t = np.arange(path.frames) / FPS
    return np.flatnonzero((t > t0 + 1.5 / FPS) & (t < t1 - 1.5 / FPS))


@pytest.mark.parametrize("radius", [0.5, 2.0, 3.5])
@pytest.mark.parametrize("direction", ["left", "right"])
def test_circle_points_lie_on_the_circle(radius: float, direction: str) -> None:
    path = T.parse_inline(f"circle:radius={radius},dir={direction}", frames=196)
    centre = np.array([radius if direction == "left" else -radius, 0.0])  # centre to the walker's side at the start
    d = np.linalg.norm(path.points[path.mask][:, [0, 2]] - centre, axis=1)
    assert np.all(np.abs(d - radius) <= 0.01 * radius)
    # It closes: back at the start, heading one full turn further (a small circle at walking
    # pace ends before the motion does; the frames after it are left free).
    end = path.end_frame - 1
    np.testing.assert_allclose(path.points[end, [0, 2]], [0, 0], atol=0.07)
    assert abs(abs(path.heading[end] - path.heading[0]) - 2 * math.pi) < 0.1
    assert path.mask.all() == (radius >= 1.0)


def test_paths_start_at_the_origin_heading_plus_z_at_pelvis_height() -> None:
    path = T.parse_inline("line:length=2", frames=60)
    np.testing.assert_allclose(path.points[0], [0, standing_pelvis_height(), 0], atol=1e-6)
    assert path.points[5, 2] > 0 and abs(path.points[5, 0]) < 1e-6
    assert np.allclose(path.points[:, 1], standing_pelvis_height())


MULTI = [
    "line:length=1,speed=1;arc:radius=1.5,angle=90,right,speed=1.4;s-curve:length=2,speed=1.1;circle:radius=0.8,speed=1.5",
    "s-curve:length=4,width=1.5 > arc:radius=1,angle=180 > line:length=1.5",
    "polyline:points=0/2|2/2|2/0,corner_radius=0.5,speed=1.2",
]


@pytest.mark.parametrize("spec", MULTI)
def test_speed_is_constant_along_each_segment(spec: str) -> None:
    path = T.parse_inline(spec, frames=196)
    step = np.linalg.norm(np.diff(path.points[:, [0, 2]].astype(np.float64), axis=0), axis=1) * FPS
    for k, v in enumerate(path.speeds):
        frames = _segment_frames(path, k)
        if v == 0 or len(frames) < 2:
            continue
        speeds = step[frames[:-1]]
        assert np.all(np.abs(speeds - v) <= 0.02 * v), (k, speeds.min(), speeds.max(), v)


@pytest.mark.parametrize("spec", MULTI)
def test_joins_are_continuous_in_position_and_heading(spec: str) -> None:
    segments = T.parse_segments(spec)
    state = (0.0, 0.0, 0.0)
    for seg in segments:
        # Sample the segment alone, densely, starting from where the previous one ended.
        timed = seg.model_copy(update={"speed": None, "duration": 1.8})
        path = T.render_path([timed], frames=400, fps=200.0, start=state[:2], heading=state[2])
        pts = path.points[path.mask][:, [0, 2]].astype(np.float64)
        assert np.linalg.norm(pts[0] - state[:2]) < 1e-4  # position continuous
        first_dir = pts[3] - pts[0]
        assert abs(math.remainder(math.atan2(first_dir[0], first_dir[1]) - math.radians(state[2]), 2 * math.pi)) < 0.05
        x, z, h = T.end_state([seg], start=state[:2], heading=state[2])
        last_dir = pts[-1] - pts[-4]
        assert abs(math.remainder(math.atan2(last_dir[0], last_dir[1]) - math.radians(h), 2 * math.pi)) < 0.05
        np.testing.assert_allclose(pts[-1], [x, z], atol=1e-3)
        state = (x, z, h)
    # And the rendered whole path has no jump anywhere.
    timed = [s.model_copy(update={"speed": None, "duration": 1.0}) for s in segments]
    whole = T.render_path(timed, frames=200 * len(timed) + 1, fps=200.0)
    steps = np.linalg.norm(np.diff(whole.points[whole.mask][:, [0, 2]], axis=0), axis=1)
    assert steps.max() < max(s.length for s in segments) / 200 * 1.05


def test_polyline_passes_through_its_points() -> None:
    seg = T.Polyline(points=[(0, 2), (2, 2), (2, 0)], corner_radius=0.5)
    path = T.render_path([seg], frames=3000, fps=300.0, speed=1.0)
    pts = path.points[path.mask][:, [0, 2]]
    for p in [(0, 2), (2, 2), (2, 0)]:
        assert np.linalg.norm(pts - np.array(p), axis=1).min() < 0.01
    np.testing.assert_allclose(pts[-1], [2, 0], atol=1e-3)


def test_s_curve_returns_to_its_line_and_heading() -> None:
    x, z, h = T.end_state([T.SCurve(length=4, width=2)])
    assert abs(x) < 1e-6 and abs(z - 4) < 1e-6 and abs(h) < 1e-3
    path = T.render_path([T.SCurve(length=4, width=2)], frames=400, fps=50.0, speed=1.0)
    lateral = path.points[path.mask][:, 0]
    assert lateral.max() == pytest.approx(1.0, abs=0.01) and lateral.min() == pytest.approx(-1.0, abs=0.01)


def test_hold_stands_still_and_fills_the_rest() -> None:
    path = T.parse_inline("s-curve:length=4,then=hold", frames=196)
    assert isinstance(path.segments[-1], T.Hold)
    assert path.speeds[0] == pytest.approx(T.WALK_SPEED)
    hold = _segment_frames(path, 1)
    assert np.ptp(path.points[hold], axis=0).max() < 1e-6
    assert path.mask.all()


def test_untimed_path_fills_the_motion_and_an_explicit_speed_leaves_frames_free() -> None:
    fitted = T.parse_inline("circle:radius=2", frames=196)
    assert fitted.speeds[0] == pytest.approx(2 * math.pi * 2 / (195 / FPS))
    assert fitted.mask.all()
    timed = T.parse_inline("line:length=3,speed=1.5", frames=196)
    assert timed.end_frame == 41 and not timed.mask[41:].any()


def test_grammar_aliases_and_units() -> None:
    segs = T.parse_segments("straight:len=2m,speed=1.5m/s; turn:r=1,angle=90deg,cw; wait:frames=20")
    assert [s.type for s in segs] == ["line", "arc", "hold"]
    assert segs[1].direction == "right" and segs[2].duration == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("spiral:radius=2", "unknown kind"),
        ("circle:radius=abc", "not a number"),
        ("circle:radius=-1", "greater than 0"),
        ("circle", "radius"),
        ("line:length=3,colour=red", "colour"),
        ("polyline:points=1,2", "X/Z"),
        ("line:length=30", "m/s"),
        ("", "empty"),
    ],
)
def test_bad_specs_say_what_is_wrong(spec: str, message: str) -> None:
    with pytest.raises(SpecError, match=message):
        T.parse_inline(spec, frames=196)


def test_a_path_that_cannot_fit_says_how_to_fix_it() -> None:
    with pytest.raises(SpecError, match=r"raise the speed|lengthen the motion"):
        T.parse_inline("line:length=10,speed=1", frames=196)


def test_keyframe_heights_ease_the_pelvis_down_and_back() -> None:
    path = T.parse_inline("circle:radius=2", frames=196)
    y = T.apply_keyframe_heights(path.points, path.mask, {100: 0.6}, fps=FPS)[:, 1]
    assert y[100] == pytest.approx(0.6, abs=1e-5)
    assert y[0] == pytest.approx(standing_pelvis_height()) and y[-1] == pytest.approx(standing_pelvis_height())
    assert np.all(np.abs(np.diff(y)) * FPS < 2.0)  # eases, no jump
