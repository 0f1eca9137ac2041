"""``ikmo plan``: images and words → a validated MotionSpec JSON for ``ikmo generate --spec``."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import typer


def plan_command(
    text: str = typer.Option("", "--text", "-t", help="What the person does, e.g. 'walk in a circle of radius 2 m, kick at frame 100'."),
    keyframe: list[str] = typer.Option([], "--keyframe", "-k", help="POSE_OR_IMAGE@FRAME (photo.jpg@40, pose.npy@2.5s, pose:kick@100); repeatable."),
    trajectory: str | None = typer.Option(None, "--trajectory", help="Inline path, e.g. 'circle:radius=2' or 's-curve:length=4,then=hold'."),
    video: Path | None = typer.Option(None, "--video", help="Take keyframes from this clip."),
    video_keyframes: int | None = typer.Option(None, "--video-keyframes", help="How many evenly spaced video frames to use."),
    video_times: str | None = typer.Option(None, "--video-times", help="Or: comma-separated timestamps in seconds."),
    length: int | None = typer.Option(None, "--length", help="Motion length in frames (20 fps, at most 196)."),
    speed: float | None = typer.Option(None, "--speed", help="Walking speed in m/s for path segments without one."),
    facing: str = typer.Option("path", "--facing", help="'path': keyframes face along the path; 'camera': keep the facing seen in the image."),
    captions: bool = typer.Option(True, "--captions/--no-captions", help="Describe keyframe poses in the prompt."),
    smpl_model: Path | None = typer.Option(None, "--smpl-model", help="SMPL model .npz (or folder) for SMPL-parameter keyframes."),
    chat: bool = typer.Option(False, "--chat", help="Plan in a conversation (asks back when something is missing)."),
    schema: bool = typer.Option(False, "--schema", help="Print the MotionSpec JSON Schema (or write it to -o) and exit."),
    llm_base_url: str | None = typer.Option(None, "--llm-base-url", help="OpenAI-compatible endpoint (env IKMO_LLM_BASE_URL); default: offline rules."),
    llm_model: str | None = typer.Option(None, "--llm-model", help="Model name (env IKMO_LLM_MODEL; default: the server's first)."),
    llm_api_key: str | None = typer.Option(None, "--llm-api-key", help="API key (env IKMO_LLM_API_KEY or OPENAI_API_KEY)."),
    preview: Path | None = typer.Option(None, "--preview", help="Also draw the plan (path and keyframes) to this PNG."),
    output: Path | None = typer.Option(None, "--output", "-o", help="Where to write the spec JSON."),
) -> None:
    """Turn text, keyframe images/poses, a path and/or a video into one validated MotionSpec."""
    from rich.console import Console

    from ikmo.errors import IkmoError, print_error

    console = Console(stderr=True)
    try:
        if schema:
            from ikmo.spec import MotionSpec
            from ikmo.utils.atomic import write_text_atomic

            text_schema = json.dumps(MotionSpec.json_schema(), indent=2)
            if output:
                write_text_atomic(output, text_schema + "\n")
                console.print(f"wrote the MotionSpec JSON Schema to {output}")
            else:
                sys.stdout.write(text_schema + "\n")
            return
        if output is None:
            raise typer.BadParameter("give -o spec.json (or --schema)", param_hint="--output")
        if facing not in ("path", "camera"):
            raise typer.BadParameter("expected 'path' or 'camera'", param_hint="--facing")
        spec = _plan(
            console, text=text, keyframe=keyframe, trajectory=trajectory, video=video, video_keyframes=video_keyframes,
            video_times=video_times, length=length, speed=speed, facing=facing, captions=captions, smpl_model=smpl_model,
            chat=chat, llm_base_url=llm_base_url, llm_model=llm_model, llm_api_key=llm_api_key,
        )  # fmt: skip
        if spec is None:
            console.print("[yellow]no plan was made; nothing written[/]")
            raise typer.Exit(1)
        spec.save(output)
        _report(console, spec, output)
        if preview:
            from ikmo.agents.plotting import plot_spec

            plot_spec(spec, preview)
            console.print(f"preview: {preview}")
    except IkmoError as e:
        print_error(e)
        raise typer.Exit(1) from None


def _plan(console: object, *, text: str, keyframe: list[str], trajectory: str | None, video: Path | None, video_keyframes: int | None,
          video_times: str | None, length: int | None, speed: float | None, facing: str, captions: bool, smpl_model: Path | None,
          chat: bool, llm_base_url: str | None, llm_model: str | None, llm_api_key: str | None):  # type: ignore[no-untyped-def]  # fmt: skip
    import os

    from ikmo.agents.keyframes import parse_keyframe_arg
    from ikmo.agents.planner import PlanInputs, compose_spec, rule_based_draft
    from ikmo.errors import SpecError

    times = None
    if video_times:
        try:
            times = [float(t) for t in video_times.split(",") if t.strip()]
        except ValueError:
            raise SpecError(f"--video-times {video_times!r}: expected comma-separated seconds, e.g. 0.5,1.5,3") from None
    if video is not None and video_keyframes is None and times is None:
        raise SpecError("--video needs --video-keyframes N or --video-times")
    inputs = PlanInputs(
        keyframes=[parse_keyframe_arg(k) for k in keyframe], video=video, video_keyframes=video_keyframes, video_times=times,
        smpl_model=smpl_model, captions=captions, facing=facing,  # type: ignore[arg-type]
    )  # fmt: skip
    backend: object = "rule"
    if llm_base_url or os.environ.get("IKMO_LLM_BASE_URL"):
        from ikmo.agents.llm import LLMConfig, OpenAIPlanner

        backend = OpenAIPlanner(LLMConfig(base_url=llm_base_url, model=llm_model, api_key=llm_api_key))
    if chat:
        return _chat(console, backend, inputs, text=text, trajectory=trajectory, length=length, speed=speed)
    if backend == "rule":
        draft = rule_based_draft(text, keyframes=inputs.keyframes, trajectory=trajectory, length=length, speed=speed)
        return compose_spec(draft, inputs, request=text)
    request = text + (f" (path: {trajectory})" if trajectory else "")
    spec, draft = backend.plan([{"role": "user", "content": request}], inputs, request=request, ask=False)  # type: ignore[attr-defined]
    if trajectory:  # the inline path wins over the model's reading of it
        from ikmo.agents.trajectory import parse_segments
        from ikmo.spec import SegmentTrajectory

        draft.trajectory = SegmentTrajectory(segments=parse_segments(trajectory), speed=speed)
        draft.notes.append("the --trajectory path replaced the model's")
        spec = compose_spec(draft, inputs, request=text, planner=backend.name)  # type: ignore[attr-defined]
    return spec


def _chat(console, backend, inputs, *, text, trajectory, length, speed):  # type: ignore[no-untyped-def]
    from rich.console import Console

    from ikmo.agents.dialogue import Dialogue

    out = Console()
    dialogue = Dialogue(backend, inputs, trajectory=trajectory, length=length, speed=speed)
    message = text
    out.print("[bold]ikmo plan[/] — describe the motion; 'ok' saves, an empty line or Ctrl-D stops.")
    while True:
        if not message:
            try:
                message = input("you> ").strip()
            except EOFError:
                message = ""
            if not message:
                return dialogue.spec
        turn = dialogue.send(message)
        out.print(f"[cyan]ikmo>[/] {turn.reply}")
        if turn.done:
            return turn.spec
        message = ""


def _report(console, spec, output: Path) -> None:  # type: ignore[no-untyped-def]
    from ikmo.agents.dialogue import summarize

    console.print(f"[green]wrote[/] {output}")
    console.print(summarize(spec))
    for note in spec.provenance.notes:
        console.print(f"  [dim]{note}[/]")


def register(app: typer.Typer) -> None:
    app.command("plan")(plan_command)
