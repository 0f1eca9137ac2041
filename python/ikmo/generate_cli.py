"""``ikmo generate``: the main job — text, a trajectory and keyframes in, motion files out."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from ikmo.schedules import DEFAULT_SCHEDULE, schedule_help
from ikmo.smoothing import SMOOTHING

if TYPE_CHECKING:
    from ikmo.motion_file import MotionFile
    from ikmo.spec import MotionSpec


def generate(
    text: list[str] = typer.Option([], "--text", "-t", help="What the person does, in words; 'TEXT @START:STOP' times a text in a long motion (repeatable)."),
    trajectory: str = typer.Option(None, "--trajectory", help="Inline pelvis path, e.g. circle:radius=2 or 'line:length=3;hold'."),
    keyframe: list[str] = typer.Option([], "--keyframe", "-k", help="POSE_OR_IMAGE@FRAME (image, .npy/.json pose, or pose:NAME); repeatable."),
    joint_path: list[str] = typer.Option([], "--joint-path", help="JOINT:FILE world-frame targets of any joint (rows x,y,z per frame from 0, or frame,x,y,z; .npy/.json/.csv); repeatable."),
    body_path: list[str] = typer.Option([], "--body-path", help="JOINT:FILE targets relative to the pelvis and its heading (x left, y up, z forward); repeatable."),
    facing: list[str] = typer.Option([], "--facing", help="DEGREES@FRAME the body faces at a frame (0: +Z, where it starts facing; 90: its left); repeatable."),
    spec: Path = typer.Option(None, "--spec", help="A MotionSpec JSON file (from `ikmo plan`)."),
    length: int = typer.Option(None, "--length", help="Frames at 20 fps, up to 1200 (default: from the path, else 196); beyond 196 in overlapping windows."),
    out: Path = typer.Option(Path("motion.npz"), "--out", "-o", help="Output .npz (numbered when --num-samples > 1)."),
    bvh: Path = typer.Option(None, "--bvh", help="Also write a BVH file."),
    glb: Path = typer.Option(None, "--glb", help="Also write a glTF binary (GLB)."),
    rig: str = typer.Option("default", "--rig", help="Rig of the --bvh/--glb files: default | mixamo | smpl | ue5."),
    png: Path = typer.Option(None, "--png", help="Also render the paper-style figure."),
    model: Path = typer.Option(None, "--model", "-m", help="Checkpoint folder (default: the shipped model)."),
    variant: str = typer.Option(None, "--variant", help="A ControlNet variant stored with the checkpoint."),
    samples: int = typer.Option(1, "--num-samples", "-n", min=1, max=64, help="Motions to sample; sample i has seed seed+i and equals a single run with that seed."),
    seed: int = typer.Option(0, "--seed"),
    schedule: str = typer.Option(DEFAULT_SCHEDULE, "--schedule", help=f"Sampling schedule ({schedule_help()})."),
    steps: int = typer.Option(None, "--steps", help="Sampler steps (respaced), replacing the schedule's; 1000 = full DDPM."),
    guidance_scale: float = typer.Option(2.5, "--guidance-scale", help="Classifier-free guidance on the text."),
    tau: float = typer.Option(None, "--tau", help="Motion Optimization strength (default 20)."),
    controlnet: bool = typer.Option(True, "--controlnet/--no-controlnet", help="Use the Motion ControlNet."),
    optimization: bool = typer.Option(True, "--optimization/--no-optimization", help="Use Motion Optimization."),
    foot_plant: bool = typer.Option(True, "--foot-plant/--no-foot-plant", help="Sampler's last stage: hold grounded feet still in the features; pelvis and keyframes untouched."),
    foot_cleanup: bool = typer.Option(True, "--foot-cleanup/--no-foot-cleanup", help="Finishing: pin planted feet (two-bone IK) and lift any foot out of the floor; the pelvis path and keyframe frames are untouched."),
    smoothing: float = typer.Option(SMOOTHING, "--smoothing", min=0.0, max=1e4, help="Finishing: strength λ of the jitter removal that holds the controls and grounded feet, and of the legs' smoothing after the foot clean-up (3λ for the feet; 0: both off)."),
    threads: int = typer.Option(0, "--threads", help="CPU threads (0: default)."),
    server: str = typer.Option(None, "--server", help="Generate on a running `ikmo serve` at this URL (e.g. http://127.0.0.1:8765)."),
    quiet: bool = typer.Option(False, "--quiet", "-q"),
) -> None:
    """Generate motion with the shipped default model (or --model) from text, a path and keyframes."""
    from rich.console import Console

    from ikmo.errors import IkmoError, print_error
    from ikmo.generate import (
        build_spec,
        load_pipeline,
        options_from_flags,
        parse_facing,
        parse_texts,
        set_threads,
        with_facing,
        with_texts,
        write_outputs,
    )

    console = Console(stderr=True, soft_wrap=True)
    try:
        set_threads(threads)
        from ikmo.export.rigs import target_rig

        target_rig(rig)  # a wrong name fails before any sampling
        prompt, segments = parse_texts(text)
        motion_spec = build_spec(
            prompt, spec_path=spec, trajectory=trajectory, keyframes=keyframe, length=length, joint_paths=joint_path, body_paths=body_path
        )
        motion_spec = with_facing(with_texts(motion_spec, segments), parse_facing(facing))
        if not quiet:
            for w in motion_spec.warnings():
                console.print(f"[yellow]note:[/] {w}")
        if server is not None:
            if model is not None or variant is not None:
                raise ValueError("--model/--variant: with --server the server's model is used (start it with `ikmo serve --model ...`)")
            flags = {
                "samples": samples, "seed": seed, "schedule": schedule, "steps": steps, "guidance_scale": guidance_scale, "tau": tau,
                "controlnet": controlnet, "optimization": optimization, "foot_plant": foot_plant, "foot_cleanup": foot_cleanup,
            }
            if smoothing != SMOOTHING:  # sent only when chosen: a server older than the option refuses the field
                flags["smoothing"] = smoothing
            motions = generate_on_server(server, motion_spec, flags, progress=not quiet)
        else:
            pipeline = load_pipeline(model, variant)
            options = options_from_flags(
                steps=steps, guidance_scale=guidance_scale, seed=seed, controlnet=controlnet, optimization=optimization,
                tau=tau, progress=not quiet, foot_plant=foot_plant, foot_cleanup=foot_cleanup, schedule=schedule,
                smoothing=smoothing,
            )
            motions = pipeline.generate_spec(motion_spec, samples=samples, options=options)
        renderers: list[str] = []
        written = write_outputs(motions, out, bvh=bvh, glb=glb, png=png, renderers=renderers, rig=rig)
    except (IkmoError, ValueError, FileNotFoundError) as e:
        print_error(e)
        raise typer.Exit(2) from None
    if not quiet:
        secs = motions[0].meta["seconds_per_motion"]
        console.print(f"[green]wrote[/] {', '.join(str(p) for p in written)}  ({secs:.1f} s per motion)")
        if renderers:
            console.print(f"pictures drawn by {', '.join(sorted(set(renderers)))}")


def generate_on_server(url: str, spec: MotionSpec, flags: dict[str, Any], *, progress: bool) -> list[MotionFile]:
    """The motions of ``spec`` from the server at ``url``, with a progress bar from its event stream."""
    from tqdm.auto import tqdm

    from ikmo.serve.client import ServeClient

    client = ServeClient(url)
    with tqdm(total=1.0, desc=f"sampling on {url}", disable=not progress, leave=False, bar_format="{l_bar}{bar}| {elapsed}") as bar:

        def show(status: dict[str, Any]) -> None:
            bar.n = float(status.get("progress", 0.0))
            bar.refresh()

        return client.generate(spec.model_dump(mode="json"), progress=show, **flags)


def register(app: typer.Typer) -> None:
    app.command("generate")(generate)
