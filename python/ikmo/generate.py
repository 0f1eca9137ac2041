"""``ikmo generate``: a MotionSpec (from a file, or built from text, an inline trajectory and
keyframes) → motion files, with the shipped default model unless another is given.

Every output is written to a temporary file first and renamed only when all outputs of the
call are ready, so a failed call leaves nothing behind.
"""

from __future__ import annotations

import contextlib
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import torch

from ikmo import kin
from ikmo.agents.spec import MotionSpec
from ikmo.control import Controls
from ikmo.diffusion import FootPlantConfig, GuidanceConfig
from ikmo.model.checkpoint import Checkpoint
from ikmo.motion_file import MotionFile
from ikmo.pipeline import GenerationOptions, IKMoPipeline, default_checkpoint_path
from ikmo.postprocess import fix_foot_skating
from ikmo.utils.atomic import atomic_path


def build_spec(
    text: str | None,
    *,
    spec_path: str | Path | None = None,
    trajectory: str | None = None,
    keyframes: Sequence[str] = (),
    length: int | None = None,
) -> MotionSpec:
    """The spec of one call: ``spec_path`` if given (``text`` then overrides its prompt),
    else planned offline from the words, the inline trajectory and ``SRC@FRAME`` keyframes."""
    if spec_path is not None:
        spec = MotionSpec.load(spec_path)
        if text:
            spec = MotionSpec.from_data({**spec.model_dump(mode="json"), "prompt": text}, where=str(spec_path))
        return spec
    if not text:
        from ikmo.errors import SpecError

        raise SpecError("nothing to generate: give --text (and optionally --trajectory/--keyframe) or --spec FILE")
    from ikmo.agents.keyframes import parse_keyframe_arg
    from ikmo.agents.planner import PlanInputs, plan

    inputs = PlanInputs(keyframes=[parse_keyframe_arg(k) for k in keyframes])
    return plan(text, inputs, trajectory=trajectory, length=length)


@dataclass
class GenerateResult:
    """The motions of one call and what was written."""

    motions: list[MotionFile]
    written: list[Path] = field(default_factory=list)
    seconds: float = 0.0


def load_pipeline(model: str | Path | None = None, variant: str | None = None, device: str = "cpu") -> IKMoPipeline:
    """The pipeline for ``model`` (default: the shipped checkpoint) and optional ``variant``."""
    path = Path(model) if model is not None else default_checkpoint_path()
    return IKMoPipeline(Checkpoint.load(path, variant=variant), device=device)


def generate_motions(
    spec: MotionSpec,
    pipeline: IKMoPipeline,
    *,
    samples: int = 1,
    options: GenerationOptions | None = None,
    foot_cleanup: bool = True,
) -> list[MotionFile]:
    """``samples`` motions for ``spec`` (seeds ``options.seed + i``), with their controls.
    ``foot_cleanup`` pins planted feet (:func:`ikmo.postprocess.fix_foot_skating`) in the
    joints; the stored features stay the sampler's output (foot planting included, if on)."""
    opts = options or GenerationOptions()
    c = spec.to_controls()
    t = spec.length
    controls = Controls.from_numpy(c.traj, c.traj_mask, c.poses, c.pose_mask).repeat(samples)
    start = time.time()
    gen = pipeline.generate([spec.prompt] * samples, [t] * samples, controls, opts)
    seconds = time.time() - start
    motions = []
    for i in range(samples):
        joints = gen.joints[i, :t]
        cleaned = foot_cleanup and pipeline.skeleton.name == "humanml3d"
        if cleaned:
            joints = fix_foot_skating(joints, gen.features[i, :t, pipeline.skeleton.slices.contacts])
        placed = kin.align_pose(joints, c.poses, c.pose_mask, c.traj, c.traj_mask)
        meta = {
            "generator": "ikmo",
            "model": str(pipeline.ckpt.meta.get("source", "")) or pipeline.ckpt.kind,
            "variant": pipeline.ckpt.meta.get("variant"),
            "seed": opts.seed + i if samples > 1 else opts.seed,
            "steps": opts.steps,
            "guidance_scale": opts.guidance_scale,
            "controlnet": opts.use_controlnet,
            "optimization": opts.optimization.to_dict() if opts.optimization is not None else None,
            "foot_plant": opts.foot_plant.to_dict() if opts.foot_plant is not None else None,
            "foot_cleanup": cleaned,
            "seconds_per_motion": seconds / samples,
            "spec": spec.model_dump(mode="json"),
        }
        motions.append(
            MotionFile(
                joints=joints,
                skeleton=pipeline.skeleton.name,
                fps=pipeline.skeleton.fps,
                text=spec.prompt,
                features=gen.features[i, :t],
                traj=c.traj,
                traj_mask=c.traj_mask,
                poses=placed,
                pose_mask=c.pose_mask,
                meta=meta,
            )
        )
    return motions


def numbered(path: Path, i: int, n: int) -> Path:
    """``out.npz`` for one sample, ``out_0.npz``, ``out_1.npz``, ... for several."""
    return path if n == 1 else path.with_name(f"{path.stem}_{i}{path.suffix}")


def write_outputs(
    motions: list[MotionFile],
    out: Path,
    *,
    bvh: Path | None = None,
    glb: Path | None = None,
    png: Path | None = None,
) -> list[Path]:
    """Write every motion (and its exports) all-or-nothing."""
    from ikmo.export import export_motion

    n = len(motions)
    targets: list[Path] = []
    with contextlib.ExitStack() as stack:
        for i, motion in enumerate(motions):
            npz = numbered(out, i, n)
            tmp = stack.enter_context(atomic_path(npz, suffix=".npz"))
            motion.save(tmp)
            targets.append(npz)
            if bvh is not None or glb is not None:
                b = stack.enter_context(atomic_path(numbered(bvh, i, n))) if bvh else None
                g = stack.enter_context(atomic_path(numbered(glb, i, n))) if glb else None
                export_motion(motion, bvh=b, glb=g)
                targets += [p for p in (numbered(bvh, i, n) if bvh else None, numbered(glb, i, n) if glb else None) if p]
            if png is not None:
                p = stack.enter_context(atomic_path(numbered(png, i, n), suffix=".png"))
                render_png(motion, p)
                targets.append(numbered(png, i, n))
    return targets


def render_png(motion: MotionFile, path: Path) -> str:
    """The paper-style picture: the Rust viewer when it is built and a graphics adapter is
    there, matplotlib otherwise. Returns which renderer drew it."""
    from ikmo.errors import IkmoError
    from ikmo.viewer import find_viewer
    from ikmo.viewer import render_png as viewer_png

    try:
        find_viewer()
        with tempfile.TemporaryDirectory(dir=path.parent) as tmp_dir:
            tmp_npz = Path(tmp_dir) / "motion.npz"
            motion.save(tmp_npz)
            viewer_png(tmp_npz, path, onion=True)
        return "ikmo-viewer"
    except IkmoError as e:  # no binary, no graphics adapter, or the viewer failed: draw with matplotlib
        import logging

        logging.getLogger("ikmo").info("ikmo-viewer unavailable (%s); rendering with matplotlib", e)
        from ikmo.render import render_motion_png

        render_motion_png(motion, path)
        return "matplotlib"


def options_from_flags(
    *,
    steps: int | None,
    guidance_scale: float,
    seed: int,
    controlnet: bool,
    optimization: bool,
    tau: float | None,
    objective: str = "ikmo",
    progress: bool = True,
    foot_plant: bool = True,
) -> GenerationOptions:
    guide = None
    if optimization:
        guide = GuidanceConfig(objective=objective) if tau is None else GuidanceConfig(tau=tau, objective=objective)
    return GenerationOptions(
        steps=steps, guidance_scale=guidance_scale, seed=seed, use_controlnet=controlnet, optimization=guide,
        foot_plant=FootPlantConfig() if foot_plant else None, progress=progress,
    )


def set_threads(n: int | None) -> None:
    if n:
        torch.set_num_threads(n)


__all__ = [
    "GenerateResult",
    "build_spec",
    "generate_motions",
    "load_pipeline",
    "numbered",
    "options_from_flags",
    "render_png",
    "write_outputs",
]
