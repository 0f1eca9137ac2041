"""``ikmo edit``: regenerate a span of a motion a user has, or fill in between every Nth frame."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer

from ikmo.schedules import DEFAULT_SCHEDULE, schedule_help

if TYPE_CHECKING:
    from ikmo.motion_file import MotionFile


def load_input(path: Path) -> MotionFile:
    """A motion file (``.npz``) or a BVH/AMC/joints ``.npy`` through the converter (22 joints, 20 fps)."""
    from ikmo.motion_file import MotionFile

    if path.suffix.lower() == ".npz":
        return MotionFile.load(path)
    from ikmo.data.converter import load_joints

    converted = load_joints(path)
    return MotionFile(joints=converted.joints.astype("float32"), skeleton="humanml3d", fps=converted.fps, text="")


def edit(
    source: Path = typer.Argument(..., help="The motion to edit: an ikmo .npz, or a .bvh/.amc/.npy read by the converter."),
    out: Path = typer.Option(..., "--out", "-o", help="Output .npz, or for a .bvh input a .bvh on the input's own hierarchy and frame rate."),
    span: str = typer.Option(None, "--span", help="START:STOP frames to regenerate (20 fps); the rest is held."),
    fill: int = typer.Option(None, "--fill", help="Keep every Nth frame as a keyframe and regenerate the frames between."),
    text: str = typer.Option(None, "--text", "-t", help="What the person does in the span (default: the file's text)."),
    free_path: bool = typer.Option(False, "--free-path", help="Let the span leave the input's pelvis path (only its ends are held)."),
    keyframe: list[str] = typer.Option([], "--keyframe", "-k", help="POSE_OR_IMAGE@FRAME inside the span (input frame numbers); repeatable."),
    bvh: Path = typer.Option(None, "--bvh", help="Also write a BVH file (the default rig)."),
    glb: Path = typer.Option(None, "--glb", help="Also write a glTF binary (GLB)."),
    png: Path = typer.Option(None, "--png", help="Also render the paper-style figure."),
    model: Path = typer.Option(None, "--model", "-m", help="Checkpoint folder (default: the shipped model)."),
    seed: int = typer.Option(0, "--seed"),
    schedule: str = typer.Option(DEFAULT_SCHEDULE, "--schedule", help=f"Sampling schedule ({schedule_help()})."),
    steps: int = typer.Option(None, "--steps", help="Sampler steps (respaced), replacing the schedule's."),
    quiet: bool = typer.Option(False, "--quiet", "-q"),
) -> None:
    """Regenerate part of a motion: frames outside --span stay exactly as they are."""
    from rich.console import Console

    from ikmo.agents.keyframes import load_pose_estimate, parse_keyframe_arg
    from ikmo.edit import edit_motion, parse_span
    from ikmo.errors import IkmoError, SpecError, print_error
    from ikmo.generate import load_pipeline, options_from_flags, write_outputs

    console = Console(stderr=True, soft_wrap=True)
    try:
        if not source.is_file():
            raise SpecError(f"{source}: no such motion file")
        as_bvh = out.suffix.lower() == ".bvh"
        if as_bvh and source.suffix.lower() != ".bvh":
            raise SpecError(f"-o {out}: a .bvh output is the input take edited on its own hierarchy, so the input must be a .bvh; "
                            f"for {source.name} write -o OUT.npz --bvh OUT.bvh (the default rig)")
        if as_bvh and (bvh or glb or png):
            raise SpecError("-o OUT.bvh writes the edited take alone; for --bvh/--glb/--png exports write -o OUT.npz")
        motion = load_input(source)
        window = parse_span(span, len(motion.joints)) if span is not None else None
        keyframes = []
        for arg in keyframe:
            req = parse_keyframe_arg(arg)
            if req.frame is None:
                raise SpecError(f"--keyframe {arg!r}: give its frame (SOURCE@FRAME)")
            pose = load_pose_estimate(req.source).pose
            keyframes.append({"frame": req.frame, "pose": pose.tolist(), "source": req.source})
        pipeline = load_pipeline(model)
        options = options_from_flags(steps=steps, guidance_scale=2.5, seed=seed, controlnet=True, optimization=True, tau=None,
                                     progress=not quiet, foot_plant=True, foot_cleanup=True, schedule=schedule)  # fmt: skip
        edited = edit_motion(pipeline, motion, span=window, fill=fill, text=text, keyframes=keyframes, keep_path=not free_path,
                             options=options, where=str(source))
        if as_bvh:
            from ikmo.edit import regenerated_frames
            from ikmo.edit_bvh import write_edited_bvh

            write_edited_bvh(source, edited.joints, regenerated_frames(len(motion.joints), window, fill), out)
            written = [out]
        else:
            written = write_outputs([edited], out, bvh=bvh, glb=glb, png=png)
    except (IkmoError, ValueError, FileNotFoundError) as e:
        print_error(e)
        raise typer.Exit(2) from None
    if not quiet:
        console.print(f"[green]wrote[/] {', '.join(str(p) for p in written)}")


def register(app: typer.Typer) -> None:
    app.command("edit")(edit)
