"""Generate a motion from inside Blender, in Blender's own Python (no ikmo installed there).

The request is built from the scene: a text prompt, a curve object as the pelvis's ground
path (its height ignored), the keyed poses of an armature (ikmo's own bones or a Mixamo/SMPL
rig) as keyframe poses, images as keyframes, and the length from the scene range. Scene
frames (24, 25, 30 fps ...) are mapped to the model's 20 fps, and the result is resampled back.
It is sent to a running ``ikmo serve``; when none answers, the ``ikmo`` command runs it as a
subprocess. :class:`GenerateJob` does the waiting on a worker thread, so Blender's UI stays
responsive and polls its progress.
"""

from __future__ import annotations

import base64
import itertools
import json
import os
import re
import shutil
import subprocess
import tempfile
import threading
import time
import urllib.error
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path

import bpy
import numpy as np

from .importer import skeleton_tables

MODEL_SKELETON = "humanml3d"
# Blender (X, Y, Z up) -> motion axes (Y up): the inverse of importer.TO_BLENDER.
FROM_BLENDER = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


class GenerateError(ValueError):
    """The scene cannot make a request (what is wrong, and where), or generation failed."""


# --- timing ------------------------------------------------------------------------------


@dataclass(frozen=True)
class SceneTiming:
    """The scene range ``start..end`` at ``fps`` against the model's ``model_fps``."""

    start: int
    end: int
    fps: float
    model_fps: float
    max_frames: int

    @property
    def model_length(self) -> int:
        """Model frames covering the scene range (its first and last frame included)."""
        return int(np.floor((self.end - self.start) / self.fps * self.model_fps + 1e-6)) + 1

    def model_frame(self, scene_frame: float) -> int:
        return round((scene_frame - self.start) / self.fps * self.model_fps)

    def scene_frame(self, model_frame: float) -> float:
        return self.start + model_frame * self.fps / self.model_fps

    def check(self) -> None:
        n = self.model_length
        if n < 2:
            raise GenerateError(f"scene range {self.start}–{self.end}: too short, give at least {self.fps / self.model_fps * 2:.0f} frames")
        if n > self.max_frames:
            seconds = (self.end - self.start) / self.fps
            raise GenerateError(
                f"scene range {self.start}–{self.end} is {seconds:.1f} s at {self.fps:g} fps; the model generates at most "
                f"{self.max_frames / self.model_fps:.1f} s ({self.max_frames} frames at {self.model_fps:g} fps): shorten the range"
            )


def scene_timing(scene: bpy.types.Scene) -> SceneTiming:
    table = skeleton_tables()[MODEL_SKELETON]
    fps = scene.render.fps / scene.render.fps_base
    return SceneTiming(scene.frame_start, scene.frame_end, float(fps), float(table["fps"]), int(table.get("max_frames", 196)))


# --- the path ----------------------------------------------------------------------------


def curve_points(obj: bpy.types.Object, resolution: int = 24) -> np.ndarray:
    """World-space points along the first spline of a Bezier or poly curve, in order."""
    from mathutils.geometry import interpolate_bezier

    if obj.type != "CURVE" or not obj.data.splines:
        raise GenerateError(f"path {obj.name!r}: expected a curve object with a spline, got a {obj.type.lower()}")
    spline = obj.data.splines[0]
    if spline.type == "BEZIER":
        knots = list(spline.bezier_points)
        pairs = list(itertools.pairwise(knots)) + ([(knots[-1], knots[0])] if spline.use_cyclic_u else [])
        pts = [knots[0].co.copy()]
        for a, b in pairs:
            pts += interpolate_bezier(a.co, a.handle_right, b.handle_left, b.co, resolution + 1)[1:]
        local = np.array([p[:] for p in pts], dtype=np.float64)
    elif spline.type == "POLY":
        local = np.array([p.co[:3] for p in spline.points], dtype=np.float64)
        if spline.use_cyclic_u:
            local = np.vstack([local, local[:1]])
    else:
        raise GenerateError(f"path {obj.name!r}: {spline.type} splines are not supported; convert it to Bezier or Poly")
    if len(local) < 2:
        raise GenerateError(f"path {obj.name!r}: the spline has fewer than two points")
    m = np.array(obj.matrix_world)
    return local @ m[:3, :3].T + m[:3, 3]


def sample_by_length(points: np.ndarray, fractions: np.ndarray) -> np.ndarray:
    """Points at ``fractions`` (0–1) of the polyline's length."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    if cum[-1] <= 0:
        return np.repeat(points[:1], len(fractions), axis=0)
    s = np.clip(fractions, 0.0, 1.0) * cum[-1]
    return np.stack([np.interp(s, cum, points[:, k]) for k in range(points.shape[1])], axis=1)


def path_fractions(obj: bpy.types.Object, timing: SceneTiming) -> tuple[np.ndarray, str]:
    """How far along the path the pelvis is at each model frame: the curve's animated
    evaluation time (``Path Animation``) if it has one, else uniform over the scene range."""
    n = timing.model_length
    curve = obj.data
    anim = curve.animation_data
    fcurve = None
    if anim is not None and anim.action is not None:
        fcurve = next((fc for fc in _action_fcurves(anim.action, anim) if fc.data_path == "eval_time"), None)
    if fcurve is not None and curve.path_duration > 0:
        frames = [timing.scene_frame(m) for m in range(n)]
        return np.array([fcurve.evaluate(f) / curve.path_duration for f in frames]), "the curve's evaluation-time animation"
    return np.linspace(0.0, 1.0, n), "uniform over the scene range"


def ground_path(obj: bpy.types.Object, timing: SceneTiming) -> tuple[np.ndarray, str]:
    """``[T, 2]`` (x, z) in metres, motion axes, one per model frame, and how it was timed."""
    fractions, how = path_fractions(obj, timing)
    world = sample_by_length(curve_points(obj), fractions) @ FROM_BLENDER.T
    return world[:, [0, 2]], how


# --- keyframe poses ------------------------------------------------------------------------


def _action_fcurves(action: bpy.types.Action, anim=None) -> list:
    """Every F-curve of an action: a layered action's channel bags (Blender 4.4+), else the legacy list."""
    if hasattr(action, "layers") and len(action.layers):
        slot = getattr(anim, "action_slot", None) if anim is not None else None
        out = []
        for layer in action.layers:
            for strip in layer.strips:
                for bag in strip.channelbags:
                    if slot is None or bag.slot == slot:
                        out += list(bag.fcurves)
        return out
    return list(getattr(action, "fcurves", []))


def joint_maps() -> dict[str, dict]:
    """Built-in rig maps shipped in the add-on (written from ikmo's joint maps when it is built)."""
    with open(os.path.join(os.path.dirname(__file__), "joint_maps.json"), encoding="utf-8") as f:
        return json.load(f)


def _loose(name: str) -> str:
    return name.split(":")[-1].lower()


def joint_sources(arm: bpy.types.Object) -> dict[str, dict[str, float]]:
    """For each model joint, the bone heads (name → weight) that give it: the ikmo bone of
    that name, else the first built-in rig map (Mixamo/SMPL names) that covers every joint."""
    names = skeleton_tables()[MODEL_SKELETON]["joint_names"]
    bones = {b.name: b.name for b in arm.data.bones}
    if all(n in bones for n in names):
        return {n: {n: 1.0} for n in names}
    loose = {_loose(b): b for b in bones} | {_loose(b) + "_end": b + "_end" for b in bones}  # "_end": the bone's tail
    maps = joint_maps()
    missing_by_map = {}
    for map_name, joints in maps.items():
        found, missing = {}, []
        for joint in names:
            spec = joints[joint]
            options = [spec] if isinstance(spec, (str, dict)) else list(spec)
            chosen = None
            for option in options:
                parts = {option: 1.0} if isinstance(option, str) else option
                resolved = {loose.get(_loose(p)): w for p, w in parts.items()}
                if None not in resolved:
                    chosen = resolved
                    break
            if chosen is None:
                missing.append(joint)
            else:
                found[joint] = chosen
        if not missing:
            return found
        missing_by_map[map_name] = missing
    detail = "; ".join(f"{k} lacks {', '.join(v[:4])}" for k, v in missing_by_map.items())
    raise GenerateError(f"armature {arm.name!r}: its bones are neither ikmo's joints nor a known rig's ({detail})")


def keyed_frames(arm: bpy.types.Object, timing: SceneTiming) -> list[int]:
    """Scene frames inside the range where the armature has keys."""
    anim = arm.animation_data
    if anim is None or anim.action is None:
        raise GenerateError(f"armature {arm.name!r} has no action: key the poses you want at their frames")
    frames = {round(kp.co[0]) for fc in _action_fcurves(anim.action, anim) for kp in fc.keyframe_points}
    return sorted(f for f in frames if timing.start <= f <= timing.end)


def armature_keyframes(context: bpy.types.Context, arm: bpy.types.Object, timing: SceneTiming) -> list[dict]:
    """Keyframe poses (joints in metres, motion axes) of the armature at each keyed frame."""
    sources = joint_sources(arm)
    names = skeleton_tables()[MODEL_SKELETON]["joint_names"]
    scene = context.scene
    keep = scene.frame_current
    out, used = [], {}
    m = np.array(arm.matrix_world)
    try:
        for f in keyed_frames(arm, timing):
            scene.frame_set(f)
            heads = {pb.name: np.array(pb.head) for pb in arm.pose.bones}
            heads |= {pb.name + "_end": np.array(pb.tail) for pb in arm.pose.bones}
            pose = np.array([sum(w * heads[b] for b, w in sources[j].items()) for j in names])
            world = (pose @ m[:3, :3].T + m[:3, 3]) @ FROM_BLENDER.T
            frame = timing.model_frame(f)
            if frame in used:
                raise GenerateError(f"armature {arm.name!r}: keys at scene frames {used[frame]} and {f} fall on the same model frame {frame}")
            used[frame] = f
            out.append({"frame": frame, "pose": world.round(5).tolist(), "source": f"{arm.name} frame {f}"})
    finally:
        scene.frame_set(keep)
    return out


# --- the model's frame -----------------------------------------------------------------------


@dataclass(frozen=True)
class Placement:
    """Where the model's frame sits in the scene. A generated motion starts with its pelvis
    above the origin facing +Z (HumanML3D's frame), so the request is moved into that frame
    (the path's start to the origin, its first direction to +Z) and the result is moved back
    by the imported objects' transform."""

    origin: tuple[float, float] = (0.0, 0.0)  # (x, z) of the path's start, motion axes
    yaw: float = 0.0  # radians: the path's first direction, 0 = +Z, pi/2 = +X

    @classmethod
    def of_path(cls, points: np.ndarray, min_step: float = 0.05) -> Placement:
        """From ground points ``[T, 2]`` (x, z): the start, and the direction to the first
        point at least ``min_step`` away (a path that never leaves the start keeps +Z)."""
        far = np.flatnonzero(np.linalg.norm(points - points[0], axis=1) >= min_step)
        yaw = 0.0 if len(far) == 0 else float(np.arctan2(*(points[far[0]] - points[0])))
        return cls((float(points[0, 0]), float(points[0, 1])), yaw)

    def to_model(self, xz: np.ndarray) -> np.ndarray:
        """``[..., 2]`` scene (x, z) → the model's frame."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        d = np.asarray(xz, np.float64) - self.origin
        return np.stack([d[..., 0] * c - d[..., 1] * s, d[..., 0] * s + d[..., 1] * c], axis=-1)

    def blender_matrix(self):
        """The transform that puts the model's frame back in the scene (Blender axes)."""
        from mathutils import Matrix

        return Matrix.Translation((self.origin[0], -self.origin[1], 0.0)) @ Matrix.Rotation(self.yaw, 4, "Z")


# --- the request ---------------------------------------------------------------------------


@dataclass
class Request:
    """What is sent: the spec, sampling options, image keyframes (read into the request)."""

    spec: dict
    options: dict
    images: list[dict] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    placement: Placement = field(default_factory=Placement)

    def body(self) -> dict:
        return {"spec": self.spec, **self.options, **({"images": self.images} if self.images else {})}


def build_request(context: bpy.types.Context, settings) -> Request:
    """The request for the scene and the panel's ``settings`` (an ``IkmoGenerateSettings``)."""
    prompt = settings.prompt.strip()
    if not prompt:
        raise GenerateError("prompt: describe the motion in words")
    timing = scene_timing(context.scene)
    timing.check()
    n = timing.model_length
    spec: dict = {"prompt": prompt, "length": n, "keyframes": [], "provenance": {"created_by": "ikmo Blender add-on", "notes": []}}
    notes = spec["provenance"]["notes"]
    notes.append(f"scene frames {timing.start}–{timing.end} at {timing.fps:g} fps → {n} frames at {timing.model_fps:g} fps")
    placement = Placement()
    if settings.path is not None:
        points, how = ground_path(settings.path, timing)
        placement = Placement.of_path(points)
        spec["trajectory"] = {"kind": "ground", "points": placement.to_model(points).round(5).tolist()}
        notes.append(f"path {settings.path.name!r} timed {how}; starts at x={placement.origin[0]:.2f}, z={placement.origin[1]:.2f} m "
                     f"heading {np.degrees(placement.yaw):.0f}°")
    if settings.armature is not None:
        keyframes = armature_keyframes(context, settings.armature, timing)
        for k in keyframes:
            pose = np.array(k["pose"])
            pose[:, [0, 2]] = placement.to_model(pose[:, [0, 2]])
            k["pose"] = pose.round(5).tolist()
        spec["keyframes"] = keyframes
    images = []
    for item in settings.images:
        path = Path(bpy.path.abspath(item.filepath))
        if not path.is_file():
            raise GenerateError(f"image keyframe at frame {item.frame}: {path} not found")
        if not timing.start <= item.frame <= timing.end:
            raise GenerateError(f"image keyframe {path.name}: frame {item.frame} is outside the scene range {timing.start}–{timing.end}")
        images.append({"frame": timing.model_frame(item.frame), "name": path.name, "data": base64.b64encode(path.read_bytes()).decode()})
    options = {"seed": int(settings.seed), "steps": int(settings.steps) if settings.steps > 0 else None}
    return Request(spec=spec, options=options, images=images, notes=list(notes), placement=placement)


# --- running it ----------------------------------------------------------------------------


class GenerateJob:
    """Runs one request on a worker thread: ``ikmo serve`` at ``url`` if it answers, else the
    ``ikmo`` command. Poll :attr:`progress` (0–1), :attr:`state` and :attr:`message`; when
    ``state`` is ``"done"``, :attr:`result` is the path of the motion file."""

    def __init__(self, request: Request, url: str, command: str = "ikmo") -> None:
        self.request = request
        self.url = url.rstrip("/")
        self.command = command
        self.progress = 0.0
        self.state = "starting"
        self.message = ""
        self.result: Path | None = None
        self.via = ""
        self._dir = Path(tempfile.mkdtemp(prefix="ikmo_blender_"))
        self._thread = threading.Thread(target=self._run, name="ikmo-generate", daemon=True)

    def start(self) -> GenerateJob:
        self._thread.start()
        return self

    def wait(self, timeout: float | None = None) -> GenerateJob:
        self._thread.join(timeout)
        return self

    @property
    def finished(self) -> bool:
        return self.state in ("done", "failed")

    def _run(self) -> None:
        try:
            if self._server_answers():
                self.via = f"ikmo serve at {self.url}"
                self._run_server()
            else:
                self.via = "the ikmo command"
                self._run_command()
            self.progress, self.state = 1.0, "done"
        except GenerateError as e:
            self.message, self.state = str(e), "failed"
        except Exception as e:  # a worker thread must never die silently
            self.message, self.state = f"{type(e).__name__}: {e}", "failed"

    # server ---------------------------------------------------------------------------------

    def _open(self, path: str, body: dict | None = None, timeout: float = 30.0):
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.url + path, data=data, method="GET" if data is None else "POST")
        if data is not None:
            req.add_header("Content-Type", "application/json")
        try:
            return urllib.request.urlopen(req, timeout=timeout)
        except urllib.error.HTTPError as e:
            try:
                detail = json.loads(e.read()).get("detail", e.reason)
            except ValueError:
                detail = e.reason
            raise GenerateError(f"ikmo serve: {e.code} {detail}") from None

    def _server_answers(self) -> bool:
        try:
            with self._open("/health", timeout=2.0) as r:
                return json.loads(r.read()).get("status") == "ok"
        except (GenerateError, urllib.error.URLError, OSError, ValueError):
            return False

    def _run_server(self) -> None:
        self.state = "queued"
        with self._open("/jobs", self.request.body()) as r:
            job = json.loads(r.read())
        while True:
            with self._open(job["status"]) as r:
                status = json.loads(r.read())
            self.state, self.progress = status["state"], float(status.get("progress", 0.0))
            if status["state"] == "failed":
                raise GenerateError(f"ikmo serve: {status.get('error', 'generation failed')}")
            if status["state"] == "done":
                break
            time.sleep(0.2)
        with self._open(job["result"] + "?format=npz&sample=0") as r:
            out = self._dir / "motion.npz"
            out.write_bytes(r.read())
        self.result = out

    # subprocess -----------------------------------------------------------------------------

    def _run_command(self) -> None:
        exe = shutil.which(self.command) or (self.command if os.path.isfile(self.command) else None)
        if exe is None:
            raise GenerateError(
                f"no ikmo server answers at {self.url} and the command {self.command!r} was not found: start `ikmo serve`, "
                "or set the ikmo command in the add-on's panel"
            )
        spec_path = self._dir / "spec.json"
        spec_path.write_text(json.dumps(self.request.spec))
        out = self._dir / "motion.npz"
        args = [exe, "generate", "--spec", str(spec_path), "-o", str(out), "--seed", str(self.request.options["seed"])]
        if self.request.options.get("steps"):
            args += ["--steps", str(self.request.options["steps"])]
        for image in self.request.images:
            path = self._dir / f"{image['frame']}_{Path(image['name']).name}"
            path.write_bytes(base64.b64decode(image["data"]))
            args += ["--keyframe", f"{path}@{image['frame']}"]
        self.state = "running"
        proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        assert proc.stderr is not None
        tail = b""
        while chunk := proc.stderr.read(256):
            tail = (tail + chunk)[-4000:]
            found = re.findall(rb"(\d+)%\|", tail)
            if found:
                self.progress = min(int(found[-1]) / 100.0, 0.99)
        if proc.wait() != 0 or not out.is_file():
            text = re.sub(r"\r[^\n]*", "", tail.decode(errors="replace")).strip()
            raise GenerateError(f"ikmo generate failed: {text.splitlines()[-1] if text else f'exit code {proc.returncode}'}")
        self.result = out
