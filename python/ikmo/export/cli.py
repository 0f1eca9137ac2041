"""``ikmo export IN --bvh out.bvh --glb out.glb [--png out.png]``.

``ikmo generate`` offers the same flags through :func:`ikmo.export.common.export_motion`.
"""

from __future__ import annotations

from pathlib import Path

import typer

from ikmo.errors import IkmoError


def load_source(path: Path):  # -> MotionFile
    """A motion file (``.npz``) or a bare joints array (``.npy``, [T, J, 3])."""
    import numpy as np

    from ikmo.errors import DataError
    from ikmo.motion_file import MotionFile
    from ikmo.skeleton import for_joint_count

    if path.suffix.lower() == ".npy":
        if not path.is_file():
            raise DataError(f"{path}: no such joints file")
        try:
            joints = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise DataError(f"{path}: cannot read as a .npy array: {e}") from None
        if joints.ndim != 3 or joints.shape[-1] != 3:
            raise DataError(f"{path}: expected joints [T, J, 3], got shape {list(joints.shape)}")
        try:
            skel = for_joint_count(joints.shape[1])
        except ValueError as e:
            raise DataError(f"{path}: {e}") from None
        return MotionFile(joints=joints, skeleton=skel.name, fps=skel.fps)
    return MotionFile.load(path)


def register(app: typer.Typer) -> None:
    @app.command("export")
    def export_cmd(
        source: Path = typer.Argument(..., help="A motion file from `ikmo generate` (.npz) or joints [T, J, 3] (.npy)."),
        bvh: Path | None = typer.Option(None, "--bvh", help="Write a BVH file (the rig's names, units and axes)."),
        glb: Path | None = typer.Option(None, "--glb", help="Write a glTF 2.0 binary (skinned skeleton + animation)."),
        png: Path | None = typer.Option(None, "--png", help="Write a picture in the paper's figure style."),
        fbx: Path | None = typer.Option(None, "--fbx", help="Write FBX through Blender's exporter (needs the blender extra: bpy)."),
        smpl: Path | None = typer.Option(None, "--smpl", help="Write SMPL/AMASS-style parameters (.npz: poses, trans, betas, mocap_framerate)."),
        smpl_model: Path | None = typer.Option(None, "--smpl-model", help="Your SMPL model file or folder (.npz; default $IKMO_SMPL_DIR)."),
        smpl_up: str = typer.Option("y", "--smpl-up", help="y: SMPL's own frame; z: AMASS's Z-up frame."),
        rig: str = typer.Option("default", "--rig", help="Target rig: default | mixamo | smpl | ue5 (names, units, axes, rest pose)."),
        lengths: str = typer.Option("mean", "--lengths", help="Bone lengths of the exported skeleton: mean | first (frame)."),
    ) -> None:
        """Export a motion to BVH / glTF / FBX (a symmetric rest pose, rotations fitted to the joint
        positions) on a named target rig, and a PNG."""
        if bvh is None and glb is None and png is None and fbx is None and smpl is None:
            raise typer.BadParameter("give at least one of --bvh, --glb, --fbx, --smpl, --png", param_hint="outputs")
        from ikmo.export.rigs import RIGS

        if rig not in RIGS:
            raise typer.BadParameter(f"expected one of {', '.join(RIGS)}, got {rig!r}", param_hint="--rig")
        from ikmo.export.common import LENGTH_MODES, export_motion

        if lengths not in LENGTH_MODES:
            raise typer.BadParameter(f"expected one of {', '.join(LENGTH_MODES)}, got {lengths!r}", param_hint="--lengths")
        try:
            motion = load_source(source)
            params = None
            if smpl is not None:  # before anything is written: a missing SMPL model stops the call
                from ikmo.export.smpl import save_smpl, smpl_parameters

                params = smpl_parameters(motion, model=smpl_model, up=smpl_up)
            report = export_motion(motion, bvh=bvh, glb=glb, png=png, fbx=fbx, lengths=lengths, rig=rig)
            if smpl is not None and params is not None:
                save_smpl(params, smpl)
                report["written"].append(str(smpl))
        except IkmoError as e:
            typer.echo(f"error: {e}", err=True)
            raise typer.Exit(2) from None
        for path in report["written"]:
            typer.echo(f"wrote {path}")
        typer.echo(
            f"{int(report['frames'])} frames; fitted skeleton vs joints: max {100 * report['max_error_m']:.3f} cm, "
            f"mean {100 * report['mean_error_m']:.3f} cm"
        )
