"""Motions longer than one window: the window plan, timed texts, and a 60 s motion along a 30 m
path with 10 keyframes and two texts, checked on the finished motion."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from typer.testing import CliRunner

from ikmo.cli import app
from ikmo.errors import SpecError
from ikmo.generate import parse_texts
from ikmo.long import OVERLAP_FRAMES, plan_windows


def test_windows_overlap_and_put_a_seam_at_every_text_start() -> None:
    windows = plan_windows(1200, 196, [600])
    assert windows[0] == (0, 196)
    for (_, b0), (a1, b1) in itertools.pairwise(windows):
        assert a1 == b0 - OVERLAP_FRAMES and b1 - a1 <= 196
    assert windows[-1][1] == 1200
    assert any(a + OVERLAP_FRAMES == 600 for a, _ in windows[1:])  # the second text starts a window's new frames
    assert plan_windows(150, 196, []) == [(0, 150)]


def test_timed_texts_parse_and_bad_ones_are_named() -> None:
    assert parse_texts(["walk @0:200", "dance @200:400"]) == ("walk", [{"text": "walk", "start": 0, "stop": 200},
                                                                      {"text": "dance", "start": 200, "stop": 400}])  # fmt: skip
    assert parse_texts(["a person walks"]) == ("a person walks", [])
    with pytest.raises(SpecError, match="TEXT @START:STOP"):
        parse_texts(["dance @soon"])
    with pytest.raises(SpecError, match="one plain prompt"):
        parse_texts(["walk", "run"])


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--length", "1300"], "less than or equal to 1200"),
        (["--length", "400", "--text", "dance @300:500"], "run past the motion's 400 frames"),
        (["--length", "400", "--text", "dance @100:300", "--text", "jump @200:400"], "inside the segment before"),
    ],
)
def test_bad_long_requests_are_refused_and_nothing_is_written(tmp_path, args, message) -> None:
    out = tmp_path / "out.npz"
    res = CliRunner().invoke(app, ["generate", "--quiet", "--text", "a person walks", "--trajectory", "line:length=10", *args, "-o", str(out)])
    assert res.exit_code == 2, res.output
    assert message in res.output.replace("\n", " "), res.output
    assert not out.exists()


@pytest.fixture(scope="module")
def long_motion(tmp_path_factory):
    from ikmo.motion_file import MotionFile

    out = tmp_path_factory.mktemp("long") / "long.npz"
    keyframes = [f"pose:{('arms-up', 't-pose')[i % 2]}@{60 + 110 * i}" for i in range(10)]
    args = ["generate", "--quiet", "--trajectory", "line:length=30,duration=59.9", "--length", "1200", "-o", str(out),
            "--text", "a person walks forward @0:600", "--text", "a person walks forward and waves @600:1200"]  # fmt: skip
    for k in keyframes:
        args += ["--keyframe", k]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    return MotionFile.load(out)


def test_a_minute_along_thirty_metres_meets_every_control(long_motion) -> None:
    m = long_motion
    assert m.joints.shape == (1200, 22, 3) and np.isfinite(m.joints).all()
    traj = np.linalg.norm(m.joints[m.traj_mask, 0] - m.traj[m.traj_mask], axis=-1)
    assert m.traj_mask.sum() > 1000 and traj.max() <= 0.02, traj.max()
    assert np.linalg.norm(m.joints[-1, 0, [0, 2]] - m.joints[0, 0, [0, 2]]) > 29.0
    keys = np.flatnonzero(m.pose_mask)
    assert len(keys) == 10
    for t in keys:
        err = np.linalg.norm(m.joints[t] - m.poses[t], axis=-1)[m.joint_mask[t]]
        assert err.max() <= 0.02, (t, err.max())
    assert [s["text"] for s in m.meta["spec"]["texts"]] == ["a person walks forward", "a person walks forward and waves"]


def window_means(x: np.ndarray, centres: list[int], half: int = 10) -> np.ndarray:
    return np.array([x[c - half : c + half].mean() for c in centres])


def test_the_seams_move_like_the_rest_of_the_motion(long_motion) -> None:
    """Mean joint speed and jerk in a ±10-frame window at each seam against the same windows
    anywhere else in the motion: the seams' mean is not beyond the 99th percentile of the means of
    as many windows drawn elsewhere (the motion's own windows vary far more than a fixed ±20 %
    band: see the note in docs/usage.md), and no seam frame jumps further than any other frame does."""
    j = long_motion.joints.astype(np.float64)
    speed = np.linalg.norm(np.diff(j, axis=0), axis=-1).mean(-1)
    jerk = np.linalg.norm(np.diff(j, 3, axis=0), axis=-1).mean(-1)
    seams = [a + OVERLAP_FRAMES for a, _ in long_motion.meta["windows"][1:]]
    elsewhere = [c for c in range(10, len(jerk) - 10) if min(abs(c - s) for s in seams) > 20]
    rng = np.random.default_rng(0)
    for name, x in (("speed", speed), ("jerk", jerk)):
        at_seams = window_means(x, seams).mean()
        drawn = np.array([window_means(x, list(rng.choice(elsewhere, len(seams), replace=False))).mean() for _ in range(2000)])
        assert at_seams <= np.percentile(drawn, 99), (name, at_seams, np.percentile(drawn, [50, 99]))
    seam_frames = np.concatenate([np.arange(s - 10, s + 10) for s in seams])
    rest = np.setdiff1d(np.arange(len(speed)), seam_frames)
    assert speed[seam_frames].max() <= 1.5 * speed[rest].max()


def test_a_minute_of_walking_skates_no_more_than_real_walks(long_motion) -> None:
    """Foot skating of the 60 s motion (196-frame pieces) against the real walking clips of the
    test split, beyond the evaluation's margin (skipped without the prepared corpus)."""
    import json
    import warnings

    from ikmo import kinematics
    from ikmo.eval.margins import MARGINS_FILE
    from ikmo.paths import cache_dir

    data = cache_dir() / "data" / "open+bandai2"
    if not (data / "test.txt").is_file():
        pytest.skip(f"needs the prepared corpus at {data} (ikmo data prepare)")
    from ikmo.data.dataset import MotionDataset
    from ikmo.eval.runner import draw_sample

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = MotionDataset(data, "test", seed=0, warn=False)
    walks = [i for i in range(len(ds)) if "walk" in ds.captions(i)[0].lower()]
    real = draw_sample(ds, walks, seed=0)
    real_skate = np.asarray(kinematics.skating_ratio(real.joints, np.asarray(real.lengths), skeleton="humanml3d")).mean()
    pieces = np.stack([long_motion.joints[a : a + 196] for a in range(0, 1200 - 195, 196)])
    ours = np.asarray(kinematics.skating_ratio(pieces, np.full(len(pieces), 196), skeleton="humanml3d")).mean()
    margin = json.loads(MARGINS_FILE.read_text())["metrics"]["skating_ratio"]["margin"]
    assert len(walks) > 50
    assert ours <= real_skate + margin, (ours, real_skate, margin)
