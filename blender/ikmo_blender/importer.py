"""Import an ikmo ``.npz`` motion: an armature keyed on every frame, the trajectory as curves, keyframe markers.

Axes: ikmo motions are Y up, metres, facing +Z with their left at +X; Blender is Z up. The
conversion is the one Blender's own glTF and BVH importers use, ``(x, y, z) -> (x, -z, y)``,
so a motion imported here, as BVH or as glTF lands in the same place, facing Blender's front
view (-Y).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import bpy
import numpy as np

from . import rig as rigmod

# Motion axes -> Blender axes.
TO_BLENDER = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
GROUND_LIFT_M = 0.003  # curves float this far above the ground plane so they never z-fight
TRAJECTORY_RGBA = (0.13, 0.66, 0.24, 1.0)
ROOT_PATH_RGBA = (0.12, 0.12, 0.16, 1.0)


class MotionFileError(ValueError):
    """The file is not a readable ikmo motion."""


@dataclass
class Motion:
    """The parts of an ikmo motion file the add-on uses (joints in metres, motion axes)."""

    path: Path
    joints: np.ndarray
    skeleton: dict
    fps: float
    text: str = ""
    traj: np.ndarray | None = None
    traj_mask: np.ndarray | None = None
    pose_mask: np.ndarray | None = None
    poses: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    @property
    def frames(self) -> int:
        return int(self.joints.shape[0])

    @property
    def keyframes(self) -> list[int]:
        return [] if self.pose_mask is None else [int(i) for i in np.flatnonzero(self.pose_mask)]


def skeleton_tables() -> dict:
    """The skeleton tables shipped in the add-on (written from ikmo's own tables when it is built)."""
    with open(os.path.join(os.path.dirname(__file__), "skeletons.json"), encoding="utf-8") as f:
        return json.load(f)


def load_motion(path: str | os.PathLike) -> Motion:
    """Read and check an ikmo motion file (never unpickles)."""
    path = Path(path)
    if not path.is_file():
        raise MotionFileError(f"{path}: no such file")
    try:
        z = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as e:
        raise MotionFileError(f"{path}: cannot read as .npz: {e}") from None
    with z:
        if "joints" not in z.files:
            raise MotionFileError(f"{path}: not an ikmo motion file (no 'joints' array; keys: {sorted(z.files)})")
        tables = skeleton_tables()
        name = str(z["skeleton"]) if "skeleton" in z.files else "humanml3d"
        if name not in tables:
            raise MotionFileError(f"{path}: skeleton {name!r} is not one of {sorted(tables)}")
        skel = tables[name]
        n = len(skel["parents"])
        joints = np.asarray(z["joints"], dtype=np.float64)
        if joints.ndim != 3 or joints.shape[1:] != (n, 3) or joints.shape[0] == 0:
            raise MotionFileError(f"{path}: joints: expected [T, {n}, 3] for {name}, got {list(joints.shape)}")
        if not np.isfinite(joints).all():
            raise MotionFileError(f"{path}: joints: contains NaN or infinity")
        t = joints.shape[0]
        scale = 1.0 / float(skel["units_per_metre"])

        def optional(key: str, shape: tuple, dtype: type) -> np.ndarray | None:
            if key not in z.files:
                return None
            arr = np.asarray(z[key], dtype=dtype)
            if arr.shape != shape:
                raise MotionFileError(f"{path}: {key}: expected {list(shape)}, got {list(arr.shape)}")
            return arr

        fps = float(z["fps"]) if "fps" in z.files else float(skel["fps"])
        if not fps > 0:
            raise MotionFileError(f"{path}: fps: expected a positive frame rate, got {fps}")
        traj = optional("traj", (t, 3), np.float64)
        poses = optional("poses", (t, n, 3), np.float64)
        meta = {}
        if "meta" in z.files:
            try:
                meta = json.loads(str(z["meta"]))
            except json.JSONDecodeError:
                meta = {}
        return Motion(
            path=path,
            joints=joints * scale,
            skeleton=skel,
            fps=fps,
            text=str(z["text"]) if "text" in z.files else "",
            traj=None if traj is None else traj * scale,
            traj_mask=optional("traj_mask", (t,), bool),
            pose_mask=optional("pose_mask", (t,), bool),
            poses=None if poses is None else poses * scale,
            meta=meta,
        )


def resample(motion: Motion, fps: float) -> Motion:
    """The motion at another frame rate: joints and trajectory linearly interpolated in time,
    keyframe and trajectory marks moved to the nearest new frame (the scene's 24 fps from the
    model's 20)."""
    if abs(fps - motion.fps) < 1e-6 or motion.frames < 2:
        return motion
    duration = (motion.frames - 1) / motion.fps
    n = int(np.floor(duration * fps + 1e-6)) + 1
    src = np.arange(motion.frames) / motion.fps
    dst = np.arange(n) / fps

    def lerp(a: np.ndarray) -> np.ndarray:
        flat = a.reshape(motion.frames, -1)
        return np.stack([np.interp(dst, src, flat[:, k]) for k in range(flat.shape[1])], axis=1).reshape((n, *a.shape[1:]))

    def marks(mask: np.ndarray | None) -> np.ndarray | None:
        if mask is None:
            return None
        out = np.zeros(n, bool)
        out[np.clip(np.round(np.flatnonzero(mask) / motion.fps * fps).astype(int), 0, n - 1)] = True
        return out

    def at_marks(values: np.ndarray | None, mask: np.ndarray | None) -> np.ndarray | None:
        if values is None or mask is None:
            return None if values is None else lerp(values)
        out = np.zeros((n, *values.shape[1:]))
        for f in np.flatnonzero(mask):
            out[min(round(f / motion.fps * fps), n - 1)] = values[f]
        return out

    return Motion(
        path=motion.path, joints=lerp(motion.joints), skeleton=motion.skeleton, fps=float(fps), text=motion.text,
        traj=at_marks(motion.traj, motion.traj_mask), traj_mask=marks(motion.traj_mask), pose_mask=marks(motion.pose_mask),
        poses=at_marks(motion.poses, motion.pose_mask), meta={**motion.meta, "resampled_from_fps": motion.fps},
    )


def rig_skeleton(table: dict) -> rigmod.RigSkeleton:
    return rigmod.RigSkeleton.from_table(table["joint_names"], table["parents"], np.array(table["raw_offsets"]), table["chains"])


def _tail_child(skel: rigmod.RigSkeleton, j: int) -> int | None:
    """The child a bone points at: the only one, or for a branching joint the one most upwards (the spine)."""
    kids = skel.children(j)
    if not kids:
        return None
    return max(kids, key=lambda c: skel.rest_directions[c][1])


def _new_collection(context: bpy.types.Context, name: str) -> bpy.types.Collection:
    coll = bpy.data.collections.new(name)
    context.scene.collection.children.link(coll)
    return coll


def _material(name: str, rgba: tuple[float, float, float, float], emission: float = 0.0) -> bpy.types.Material:
    mat = bpy.data.materials.get(name) or bpy.data.materials.new(name)
    mat.use_nodes = True
    mat.diffuse_color = rgba
    bsdf = mat.node_tree.nodes.get("Principled BSDF")
    if bsdf is not None:
        bsdf.inputs["Base Color"].default_value = rgba
        bsdf.inputs["Alpha"].default_value = rgba[3]
        bsdf.inputs["Roughness"].default_value = 0.7
        if emission > 0:
            bsdf.inputs["Emission Color"].default_value = rgba
            bsdf.inputs["Emission Strength"].default_value = emission
    if rgba[3] < 1.0 and hasattr(mat, "surface_render_method"):
        mat.surface_render_method = "BLENDED"
    return mat


def _fcurves(obj: bpy.types.Object, action: bpy.types.Action):
    """The F-curve collection to fill: a layered action's channel bag (Blender 4.4+), else the legacy list."""
    if hasattr(action, "layers") and hasattr(action, "slots"):
        slot = action.slots.new(id_type="OBJECT", name=obj.name)
        layer = action.layers.new("Layer")
        strip = layer.strips.new(type="KEYFRAME")
        obj.animation_data.action = action
        obj.animation_data.action_slot = slot
        return strip.channelbag(slot, ensure=True).fcurves
    obj.animation_data.action = action
    return action.fcurves


def _key(fcurves, data_path: str, index: int, frames: np.ndarray, values: np.ndarray) -> None:
    fc = fcurves.new(data_path, index=index)
    fc.keyframe_points.add(len(frames))
    fc.keyframe_points.foreach_set("co", np.column_stack([frames, values]).astype(np.float32).ravel())
    for kp in fc.keyframe_points:
        kp.interpolation = "LINEAR"
    fc.update()


def build_armature(context: bpy.types.Context, motion: Motion, collection: bpy.types.Collection, lengths: str = "mean",
                   frame_start: int = 1):
    """Fit the rig and make an armature keyed on every frame (scene frames ``frame_start`` onwards)."""
    skel = rig_skeleton(motion.skeleton)
    fitted = rigmod.fit_rig(motion.joints, skel, lengths)
    names = skel.joint_names
    n = skel.n_joints
    rest = fitted.rest_positions() + fitted.root_positions[0]  # rest pose standing where the motion starts
    rest_b = rest @ TO_BLENDER.T

    data = bpy.data.armatures.new(f"{motion.path.stem}_skeleton")
    data.display_type = "OCTAHEDRAL"
    arm = bpy.data.objects.new(f"ikmo_{motion.path.stem}", data)
    collection.objects.link(arm)
    for o in context.view_layer.objects:
        o.select_set(False)
    context.view_layer.objects.active = arm
    arm.select_set(True)

    bpy.ops.object.mode_set(mode="EDIT")
    edit = data.edit_bones
    bones = []
    for j in range(n):
        b = edit.new(names[j])
        b.head = rest_b[j].tolist()
        c = _tail_child(skel, j)
        if c is not None and np.linalg.norm(rest_b[c] - rest_b[j]) > 1e-4:
            tail = rest_b[c]
        else:
            d = TO_BLENDER @ skel.rest_directions[j] if np.linalg.norm(skel.rest_directions[j]) > 0 else np.array([0, 0, 1.0])
            tail = rest_b[j] + d * max(0.5 * float(np.linalg.norm(fitted.offsets[j])), 0.05)
        b.tail = tail.tolist()
        b.roll = 0.0
        bones.append(b)
    for j, p in enumerate(skel.parents):
        if p >= 0:
            bones[j].parent = bones[p]
            bones[j].use_connect = False
    bpy.ops.object.mode_set(mode="OBJECT")

    # Pose basis of bone b: A_b^-1 C L_b C^-1 A_b, with A_b the bone's rest orientation (armature
    # space), C the axis change and L_b the rig's parent-relative rotation in motion axes.
    rest_rot = np.array([np.array(data.bones[names[j]].matrix_local)[:3, :3] for j in range(n)])  # [J, 3, 3]
    local = fitted.local_rotations  # [T, J, 3, 3]
    conj = np.einsum("jba,bc->jac", rest_rot, TO_BLENDER)  # A_b^T C
    basis = np.einsum("jab,tjbc,jcd->tjad", conj, local, np.swapaxes(conj, -1, -2))
    quats = rigmod.matrix_to_quaternion(basis)  # [T, J, 4] x, y, z, w
    root_loc = (fitted.root_positions @ TO_BLENDER.T - rest_b[0]) @ rest_rot[0]  # A_root^T (head - rest head)

    arm.rotation_mode = "QUATERNION"
    for pb in arm.pose.bones:
        pb.rotation_mode = "QUATERNION"
    arm.animation_data_create()
    action = bpy.data.actions.new(f"{motion.path.stem}_motion")
    fcurves = _fcurves(arm, action)
    frames = np.arange(frame_start, frame_start + motion.frames, dtype=np.float64)
    for j in range(n):
        path = f'pose.bones["{names[j]}"].rotation_quaternion'
        for i, comp in enumerate((3, 0, 1, 2)):  # Blender stores w, x, y, z
            _key(fcurves, path, i, frames, quats[:, j, comp])
    for i in range(3):
        _key(fcurves, f'pose.bones["{names[0]}"].location', i, frames, root_loc[:, i])

    arm["ikmo_source"] = str(motion.path)
    arm["ikmo_skeleton"] = motion.skeleton["name"]
    arm["ikmo_text"] = motion.text
    arm["ikmo_fps"] = motion.fps
    arm["ikmo_frames"] = motion.frames
    arm["ikmo_keyframes"] = motion.keyframes
    arm["ikmo_fit_max_error_m"] = float(np.linalg.norm(fitted.joint_positions() - motion.joints, axis=-1).max())
    return arm, fitted


def _polyline(name: str, runs: list[np.ndarray], collection, material, bevel: float) -> bpy.types.Object:
    curve = bpy.data.curves.new(name, type="CURVE")
    curve.dimensions = "3D"
    curve.bevel_depth = bevel
    curve.bevel_resolution = 2
    for run in runs:
        spline = curve.splines.new("POLY")
        spline.points.add(len(run) - 1)
        spline.points.foreach_set("co", np.column_stack([run, np.ones(len(run))]).astype(np.float32).ravel())
    curve.materials.append(material)
    obj = bpy.data.objects.new(name, curve)
    collection.objects.link(obj)
    return obj


def _dots(name: str, points: np.ndarray, collection, material, radius: float) -> bpy.types.Object:
    import bmesh

    mesh = bpy.data.meshes.new(name)
    bm = bmesh.new()
    for p in points:
        m = np.eye(4)
        m[:3, 3] = p
        bmesh.ops.create_uvsphere(bm, u_segments=12, v_segments=8, radius=radius, matrix=m.tolist())
    bm.to_mesh(mesh)
    bm.free()
    mesh.materials.append(material)
    obj = bpy.data.objects.new(name, mesh)
    collection.objects.link(obj)
    return obj


def build_paths(motion: Motion, collection) -> list[bpy.types.Object]:
    """The target trajectory (green, on the ground) and the generated root path (dark), as curves."""
    made = []
    root = motion.joints[:, 0] @ TO_BLENDER.T
    root[:, 2] = GROUND_LIFT_M
    made.append(_polyline("ikmo_root_path", [root], collection, _material("ikmo_root_path", ROOT_PATH_RGBA), 0.006))
    if motion.traj is not None and motion.traj_mask is not None and motion.traj_mask.any():
        target = motion.traj @ TO_BLENDER.T
        target[:, 2] = 2 * GROUND_LIFT_M
        idx = np.flatnonzero(motion.traj_mask)
        runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
        green = _material("ikmo_trajectory", TRAJECTORY_RGBA, emission=0.3)
        lines = [target[r] for r in runs if len(r) > 1]
        lone = [target[r[0]] for r in runs if len(r) == 1]
        if lines:
            made.append(_polyline("ikmo_trajectory", lines, collection, green, 0.015))
        if lone:
            made.append(_dots("ikmo_trajectory_points", np.array(lone), collection, green, 0.04))
    return made


def import_motion(context: bpy.types.Context, filepath: str | os.PathLike, *, lengths: str = "mean", trajectory: bool = True,
                  markers: bool = True, set_scene: bool = True, fps: float | None = None, frame_start: int = 1,
                  name: str | None = None) -> bpy.types.Object:
    """Import one motion file; returns the armature object. ``fps``: resample to this rate
    (the scene's) instead of keeping the file's; ``frame_start``: the scene frame of its first
    frame; ``name``: the collection and armature name (default: the file's stem)."""
    motion = load_motion(filepath)
    if name is not None:
        motion.path = motion.path.with_name(f"{name}.npz")
    if fps is not None:
        motion = resample(motion, fps)
    if context.object is not None and context.object.mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    collection = _new_collection(context, f"ikmo {motion.path.stem}")
    arm, _ = build_armature(context, motion, collection, lengths, frame_start)
    if trajectory:
        for obj in build_paths(motion, collection):
            obj["ikmo_armature"] = arm.name
    scene = context.scene
    if markers:
        have = {(m.name, m.frame) for m in scene.timeline_markers}
        for f in motion.keyframes:
            name = f"key {f + frame_start}"
            if (name, f + frame_start) not in have:  # a second import of the same keys adds none
                scene.timeline_markers.new(name, frame=f + frame_start)
    if set_scene:
        fps = motion.fps
        scene.render.fps = max(1, round(fps))
        scene.render.fps_base = scene.render.fps / fps
        scene.frame_start = frame_start
        scene.frame_end = frame_start + motion.frames - 1
        scene.frame_set(frame_start)
    return arm
