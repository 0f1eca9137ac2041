"""Rule-based planner, composer, dialogue and the ``ikmo plan`` command (all offline)."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from typer.testing import CliRunner

from ikmo.agents import trajectory as T
from ikmo.agents.dialogue import Dialogue
from ikmo.agents.geometry import facing_yaw
from ikmo.agents.keyframes import parse_keyframe_arg
from ikmo.agents.planner import PlanInputs, make_prompt, parse_request, plan
from ikmo.cli import app
from ikmo.errors import SpecError
from ikmo.spec import MotionSpec


@pytest.mark.parametrize(
    ("text", "types", "check"),
    [
        ("walk in a circle of radius 2 m, kick at frame 100", ["circle"], lambda s: s[0].radius == 2),
        ("walk an S-curve 4 m long, then stand", ["s_curve", "hold"], lambda s: s[0].length_m == 4),
        ("walk forward 3 meters then turn left", ["line", "arc"], lambda s: s[1].direction == "left"),
        ("run clockwise in a circle with a diameter of 3 m", ["circle"], lambda s: s[0].radius == 1.5 and s[0].direction == "right"),
        ("walk in a square of 2 m", ["polyline"], lambda s: len(s[0].points) == 4),
        ("walk 200 cm ahead, then wait for 2 seconds", ["line", "hold"], lambda s: s[0].length_m == 2 and s[1].duration == 2),
    ],
)
def test_paths_from_words(text: str, types: list[str], check) -> None:  # type: ignore[no-untyped-def]
    parsed = parse_request(text)
    assert [s.type for s in parsed.segments] == types
    assert check(parsed.segments)


def test_speeds_lengths_and_events() -> None:
    p = parse_request("jog in a circle at 2.5 m/s for a 6 second clip and squat at 4 s")
    assert p.speed == 2.5 and p.length == 120
    assert [(e.frame, e.pose) for e in p.events] == [(80, "squat")]
    assert parse_request("walk slowly forward 2 m").speed == 0.8
    assert parse_request("stand in place and raise both arms at frame 60").in_place


def test_prompt_reads_like_a_caption() -> None:
    assert make_prompt("walk in a circle of radius 2 m, kick at frame 100") == "a person walks in a circle, kicks"
    assert make_prompt("walk 3 m forward at 1.5 m/s, then stand") == "a person walks forward, then stands"


def test_plan_offline_places_library_poses_on_the_path() -> None:
    spec = plan("walk in a circle of radius 2 m, squat at frame 60, kick at frame 120")
    assert [(k.frame, k.source) for k in spec.keyframes] == [(60, "pose:squat"), (120, "pose:kick-right")]
    pts, _, heading = spec.trajectory_arrays()
    for kf in spec.keyframes:
        pose = kf.array().astype(np.float64)
        assert abs(np.angle(np.exp(1j * (facing_yaw(pose) - heading[kf.frame])))) < 0.05
        np.testing.assert_allclose(pose[0, [0, 2]], pts[kf.frame, [0, 2]], atol=1e-3)
        assert pts[kf.frame, 1] == pytest.approx(pose[0, 1], abs=1e-3)  # the path dips for the squat
    assert spec.provenance.planner == "rule-based" and spec.provenance.request


def test_plan_with_pose_files_and_automatic_timing(tmp_path: Path) -> None:
    from ikmo.agents.poses import library_pose

    np.save(tmp_path / "a.npy", library_pose("arms-up"))
    np.save(tmp_path / "b.npy", library_pose("lunge-left"))
    inputs = PlanInputs(keyframes=[parse_keyframe_arg(str(tmp_path / "a.npy")), parse_keyframe_arg(str(tmp_path / "b.npy"))])
    spec = plan("walk an S-curve 4 m long", inputs)
    frames = [k.frame for k in spec.keyframes]
    assert frames == sorted(frames) and frames[1] - frames[0] >= 10
    assert "lunge with the left leg forward" in spec.prompt  # keyframe captions feed the prompt
    assert any("placed at frame" in n for n in spec.provenance.notes)


def test_plan_rejects_impossible_requests() -> None:
    with pytest.raises(SpecError, match="outside the motion"):
        plan("walk in a circle, kick at frame 300")
    with pytest.raises(SpecError, match="m/s"):
        plan("walk forward 40 m")


def test_dialogue_asks_for_a_missing_path_then_plans() -> None:
    d = Dialogue()
    first = d.send("a person waves and then squats at frame 120")
    assert first.spec is None and any("Where should the person go" in q for q in first.questions)
    second = d.send("walk in a circle of radius 2 m")
    assert second.spec is not None and second.spec.trajectory is not None
    assert [k.source for k in second.spec.keyframes] == ["pose:squat"]
    third = d.send("make it a circle of radius 3 m")
    assert third.spec.trajectory.segments[0].radius == 3
    done = d.send("ok")
    assert done.done and done.spec is third.spec


def test_dialogue_in_place() -> None:
    turn = Dialogue().send("stand in place and raise both arms at frame 50")
    assert turn.spec is not None and turn.spec.trajectory is None and turn.spec.keyframes[0].frame == 50


def test_cli_schema_and_plan(tmp_path: Path) -> None:
    runner = CliRunner()
    res = runner.invoke(app, ["plan", "--schema"])
    assert res.exit_code == 0
    schema = json.loads(res.stdout)
    out = tmp_path / "spec.json"
    res = runner.invoke(app, ["plan", "--text", "walk forward 2 m then stand", "--keyframe", "pose:arms-up@150", "-o", str(out)])
    assert res.exit_code == 0, res.output
    jsonschema.validate(json.loads(out.read_text()), schema)
    spec = MotionSpec.load(out)
    assert spec.keyframes[0].frame == 150 and isinstance(spec.trajectory.segments[-1], T.Hold)
    res = runner.invoke(app, ["plan", "--trajectory", "circle:radius=2", "--text", "walk", "-o", str(out)])
    assert res.exit_code == 0 and MotionSpec.load(out).trajectory.segments[0].type == "circle"


def test_cli_errors_are_one_clear_line(tmp_path: Path) -> None:
    deep = tmp_path / ("a_folder_with_a_long_name_" * 4)  # a path longer than the terminal is wide
    res = CliRunner().invoke(app, ["plan", "--text", "walk", "--keyframe", str(deep / "none.jpg@4"), "-o", str(tmp_path / "s.json")])
    assert res.exit_code == 1 and "not found" in res.output and "Traceback" not in res.output
    assert res.output.strip().count("\n") == 0, res.output
    assert not (tmp_path / "s.json").exists()


def test_chat_from_stdin(tmp_path: Path) -> None:
    out = tmp_path / "chat.json"
    res = CliRunner().invoke(app, ["plan", "--chat", "-o", str(out)], input="kick at frame 90\nwalk 3 m forward then stand\nok\n")
    assert res.exit_code == 0, res.output
    assert "Where should the person go" in res.output
    assert MotionSpec.load(out).keyframes[0].source == "pose:kick-right"


def test_an_inline_path_drops_the_words_path_assumptions() -> None:
    """`--trajectory circle:radius=2` with "walks in a circle": the path is the inline one, so
    no note says a radius was assumed for the circle the words describe."""
    with_path = plan("a person walks in a circle", trajectory="circle:radius=2")
    assert not any("radius" in n for n in with_path.provenance.notes), with_path.provenance.notes
    from_words = plan("a person walks in a circle")
    assert any("no radius given" in n for n in from_words.provenance.notes)


def test_one_pose_given_at_several_frames_keeps_each_frame() -> None:
    """A pose file or library pose used twice (once stored by its source name, so every use
    got the last frame) is a keyframe at each frame it was given."""
    from ikmo.agents.keyframes import parse_keyframe_arg
    from ikmo.agents.planner import PlanInputs, plan

    inputs = PlanInputs(keyframes=[parse_keyframe_arg(k) for k in ("pose:arms-up@20", "pose:t-pose@60", "pose:arms-up@100")])
    spec = plan("a person stands", inputs, length=140)
    assert [(k.frame, k.source) for k in spec.keyframes] == [(20, "pose:arms-up"), (60, "pose:t-pose"), (100, "pose:arms-up")]
