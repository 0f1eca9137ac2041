"""``ikmo generate``: a MotionSpec (from a file, or built from text, an inline trajectory and
keyframes) → motion files, with the shipped default model unless another is given.

Every output is written to a temporary file first and renamed only when all outputs of the
call are ready, so a failed call leaves nothing behind.
"""

from __future__ import annotations

import contextlib
import tempfile
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import torch

from ikmo.diffusion import FootPlantConfig
from ikmo.motion_file import MotionFile
from ikmo.pipeline import GenerationOptions, IKMoPipeline
from ikmo.schedules import get_schedule
from ikmo.smoothing import SMOOTHING
from ikmo.spec import MotionSpec
from ikmo.utils.atomic import atomic_path


def build_spec(
    text: str | None,
    *,
    spec_path: str | Path | None = None,
    trajectory: str | None = None,
    keyframes: Sequence[str] = (),
    length: int | None = None,
    joint_paths: Sequence[str] = (),
    body_paths: Sequence[str] = (),
) -> MotionSpec:
    """The spec of one call: ``spec_path`` if given (``text`` then overrides its prompt, and
    ``keyframes`` are added to its own), else planned offline from the words, the inline
    trajectory and ``SRC@FRAME`` keyframes; ``JOINT:FILE`` joint paths (world frame) and body
    paths (body frame) are added to either."""
    from ikmo.joint_paths import add_paths, load_joint_path
    from ikmo.spec import MAX_FRAMES

    for arg in (*joint_paths, *body_paths):
        load_joint_path(arg)  # a bad path file fails before any planning
    if spec_path is not None:
        from ikmo.agents.keyframes import add_keyframes, parse_keyframe_arg

        spec = MotionSpec.load(spec_path)
        if text:
            spec = MotionSpec.from_data({**spec.model_dump(mode="json"), "prompt": text}, where=str(spec_path))
        return add_paths(add_keyframes(spec, [parse_keyframe_arg(k) for k in keyframes]), list(joint_paths), list(body_paths))
    if not text:
        from ikmo.errors import SpecError

        raise SpecError("nothing to generate: give --text (and optionally --trajectory/--keyframe) or --spec FILE")
    from ikmo.agents.keyframes import parse_keyframe_arg
    from ikmo.agents.planner import PlanInputs, plan

    inputs = PlanInputs(keyframes=[parse_keyframe_arg(k) for k in keyframes])
    planned = plan(text, inputs, trajectory=trajectory, length=length)
    latest = max((max(load_joint_path(a).frames) + 1 for a in (*joint_paths, *body_paths)), default=0)
    if length is None and planned.length < latest <= MAX_FRAMES:  # a motion that ends with its path still reaches its joint paths
        planned = plan(text, inputs, trajectory=trajectory, length=latest)
    return add_paths(planned, list(joint_paths), list(body_paths))


def parse_texts(items: Sequence[str]) -> tuple[str | None, list[dict]]:
    """``--text`` values → (prompt, text segments): ``"walk"`` is the prompt, ``"dance @200:400"``
    the text of frames 200..399 (the first segment's text is the prompt when no plain one is given)."""
    import re

    from ikmo.errors import SpecError

    prompt, segments = None, []
    for item in items:
        m = re.fullmatch(r"\s*(.*?)\s*@\s*(\d+)\s*:\s*(\d+)\s*", item)
        if m is None:
            if "@" in item:
                raise SpecError(f"--text {item!r}: expected TEXT or 'TEXT @START:STOP' (frames), e.g. 'dance @200:400'")
            if prompt is not None:
                raise SpecError(f"--text {item!r}: give one plain prompt; time the others with @START:STOP")
            prompt = item
            continue
        segments.append({"text": m.group(1), "start": int(m.group(2)), "stop": int(m.group(3))})
    if prompt is None and segments:
        prompt = segments[0]["text"]
    return prompt, segments


def with_texts(spec: MotionSpec, segments: list[dict]) -> MotionSpec:
    """``spec`` with ``segments`` as its texts (validated again)."""
    if not segments:
        return spec
    return MotionSpec.from_data({**spec.model_dump(mode="json"), "texts": segments}, where="the spec with timed --text")


def parse_facing(items: Sequence[str]) -> list[dict]:
    """``--facing`` values ``"DEG@FRAME"`` → the spec's facing entries (heading in degrees)."""
    from ikmo.errors import SpecError

    out = []
    for item in items:
        deg, sep, frame = str(item).partition("@")
        try:
            if not sep:
                raise ValueError
            out.append({"heading": float(deg), "frame": int(frame)})
        except ValueError:
            raise SpecError(f"--facing {item!r}: expected DEGREES@FRAME, e.g. 90@60 (0 faces +Z, where the motion starts facing; "
                            "90 its left)") from None
    return out


def with_facing(spec: MotionSpec, facing: list[dict]) -> MotionSpec:
    """``spec`` with ``facing`` headings added (validated again)."""
    if not facing:
        return spec
    data = spec.model_dump(mode="json")
    return MotionSpec.from_data({**data, "facing": data.get("facing", []) + facing}, where="the spec with --facing")


@dataclass
class GenerateResult:
    """The motions of one call and what was written."""

    motions: list[MotionFile]
    written: list[Path] = field(default_factory=list)
    seconds: float = 0.0


def load_pipeline(model: str | Path | None = None, variant: str | None = None, device: str = "cpu") -> IKMoPipeline:
    """The pipeline for ``model`` (default: the shipped checkpoint) and optional ``variant``."""
    return IKMoPipeline.from_pretrained(model, variant=variant, device=device)


def generate_motions(
    spec: MotionSpec,
    pipeline: IKMoPipeline,
    *,
    samples: int = 1,
    options: GenerationOptions | None = None,
    foot_cleanup: bool | None = None,
) -> list[MotionFile]:
    """Deprecated (0.2): :meth:`IKMoPipeline.generate_spec`, which this calls."""
    warnings.warn("generate_motions is deprecated; use IKMoPipeline.generate_spec", DeprecationWarning, stacklevel=2)
    opts = options or GenerationOptions()
    if foot_cleanup is not None:
        opts = replace(opts, foot_cleanup=foot_cleanup)
    return pipeline.generate_spec(spec, samples=samples, options=opts)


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
    renderers: list[str] | None = None,
    rig: str = "default",
) -> list[Path]:
    """Write every motion (and its exports) all-or-nothing; the renderer that drew each
    picture is appended to ``renderers`` when given."""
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
                export_motion(motion, bvh=b, glb=g, rig=rig)
                targets += [p for p in (numbered(bvh, i, n) if bvh else None, numbered(glb, i, n) if glb else None) if p]
            if png is not None:
                p = stack.enter_context(atomic_path(numbered(png, i, n), suffix=".png"))
                drawn_by = render_png(motion, p)
                if renderers is not None:
                    renderers.append(drawn_by)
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
    progress: bool = True,
    foot_plant: bool = True,
    foot_cleanup: bool = True,
    schedule: str | None = None,
    smoothing: float = SMOOTHING,
) -> GenerationOptions:
    """The options of ``ikmo generate``'s flags (the guidance objective is the checkpoint's):
    the named ``schedule`` (None: the default, ``ikmo.schedules``), its step count
    replaced by ``steps`` when given."""
    plan = get_schedule(schedule)
    guide = None
    if optimization:
        guide = plan.guidance_config() if tau is None else plan.guidance_config(tau=tau)
    return GenerationOptions(
        steps=plan.steps if steps is None else steps, guidance_scale=guidance_scale, cfg_min_t=plan.cfg_min_t, seed=seed,
        use_controlnet=controlnet, optimization=guide,
        foot_plant=FootPlantConfig() if foot_plant else None, foot_cleanup=foot_cleanup, smoothing=smoothing, progress=progress,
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
