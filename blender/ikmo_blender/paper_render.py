"""A one-click scene in the paper's figure style: keyframe poses in purple, other frames as grey ghosts
fading towards the start, the target trajectory in green on a light ground, camera and sun set up to
frame the whole motion, rendered to PNG.

The ghosts are meshes built from the armature as Blender evaluates it on each chosen frame, so
what is rendered is exactly what was imported (and anything the user changed since).
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import bmesh
import bpy
import numpy as np
from mathutils import Matrix, Vector

KEYFRAME_RGBA = (0.56, 0.27, 0.82, 1.0)  # the paper's purple
GHOST_RGB = (0.42, 0.42, 0.45)
GROUND_RGB = ((0.74, 0.74, 0.76), (0.66, 0.66, 0.69))
COLLECTION = "ikmo paper render"
BONE_RADIUS_M = 0.022
JOINT_RADIUS_M = 0.03
HEAD_RADIUS_M = 0.085
DEFAULT_GHOSTS = 16


def choose_frames(frames: int, keyframes: list[int], ghosts: int = DEFAULT_GHOSTS) -> list[int]:
    """0-based frames to draw: ``ghosts`` evenly spaced ones (with the first and last) plus every keyframe."""
    spaced = np.unique(np.round(np.linspace(0, frames - 1, max(1, min(ghosts, frames)))).astype(int)).tolist()
    return sorted(set(spaced) | {k for k in keyframes if 0 <= k < frames})


def ghost_alpha(frame: int, frames: int) -> float:
    """Earlier frames are more transparent (the paper's convention)."""
    return 0.12 + 0.68 * frame / max(frames - 1, 1)


def _material(name: str, rgba: tuple[float, float, float, float]) -> bpy.types.Material:
    mat = bpy.data.materials.get(name) or bpy.data.materials.new(name)
    mat.use_nodes = True
    mat.diffuse_color = rgba
    bsdf = mat.node_tree.nodes.get("Principled BSDF")
    bsdf.inputs["Base Color"].default_value = rgba
    bsdf.inputs["Alpha"].default_value = rgba[3]
    bsdf.inputs["Roughness"].default_value = 0.6
    if rgba[3] < 1.0 and hasattr(mat, "surface_render_method"):
        mat.surface_render_method = "BLENDED"
    return mat


def _ground_material() -> bpy.types.Material:
    """Light checker of 0.5 m squares in world metres: the ground grid of the figures."""
    mat = bpy.data.materials.get("ikmo_ground") or bpy.data.materials.new("ikmo_ground")
    mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    bsdf = nodes.get("Principled BSDF")
    bsdf.inputs["Roughness"].default_value = 0.9
    coords = nodes.new("ShaderNodeTexCoord")
    checker = nodes.new("ShaderNodeTexChecker")
    checker.inputs["Scale"].default_value = 2.0  # object coordinates are metres: 2 squares per metre
    checker.inputs["Color1"].default_value = (*GROUND_RGB[0], 1.0)
    checker.inputs["Color2"].default_value = (*GROUND_RGB[1], 1.0)
    links.new(coords.outputs["Object"], checker.inputs["Vector"])
    links.new(checker.outputs["Color"], bsdf.inputs["Base Color"])
    return mat


def _clear_collection(scene: bpy.types.Scene) -> bpy.types.Collection:
    """The render collection, emptied (a second click rebuilds the scene instead of stacking ghosts)."""
    coll = bpy.data.collections.get(COLLECTION)
    if coll is None:
        coll = bpy.data.collections.new(COLLECTION)
        scene.collection.children.link(coll)
    for obj in list(coll.objects):
        bpy.data.objects.remove(obj, do_unlink=True)
    for store in (bpy.data.meshes, bpy.data.cameras, bpy.data.lights, bpy.data.materials):
        for block in list(store):
            if block.users == 0 and block.name.startswith("ikmo_"):
                store.remove(block)
    return coll


def joint_positions(scene: bpy.types.Scene, arm: bpy.types.Object, names: list[str], frame: int) -> np.ndarray:
    """World-space joint (bone head) positions of ``arm`` at scene frame ``frame``, [J, 3]."""
    scene.frame_set(frame)
    mw = arm.matrix_world
    return np.array([tuple(mw @ arm.pose.bones[n].head) for n in names])


def _stick_mesh(name: str, pos: np.ndarray, parents: list[int], head: int | None) -> bpy.types.Mesh:
    bm = bmesh.new()
    for c, p in enumerate(parents):
        if p < 0:
            continue
        a, b = Vector(pos[p]), Vector(pos[c])
        d = b - a
        if d.length < 1e-5:
            continue
        rot = d.normalized().to_track_quat("Z", "Y").to_matrix().to_4x4()
        m = Matrix.Translation((a + b) / 2) @ rot
        bmesh.ops.create_cone(bm, cap_ends=True, segments=10, radius1=BONE_RADIUS_M, radius2=BONE_RADIUS_M, depth=d.length, matrix=m)
    for j in range(len(parents)):
        r = HEAD_RADIUS_M if j == head else JOINT_RADIUS_M
        bmesh.ops.create_uvsphere(bm, u_segments=12, v_segments=8, radius=r, matrix=Matrix.Translation(Vector(pos[j])))
    mesh = bpy.data.meshes.new(name)
    bm.to_mesh(mesh)
    bm.free()
    for poly in mesh.polygons:
        poly.use_smooth = True
    return mesh


def build_scene(
    context: bpy.types.Context,
    arm: bpy.types.Object,
    *,
    ghosts: int = DEFAULT_GHOSTS,
    resolution: tuple[int, int] = (1280, 720),
    samples: int = 32,
    engine: str = "CYCLES",
    elevation_deg: float = 22.0,
    azimuth_deg: float = -60.0,
) -> dict:
    """Make the ghosts, ground, camera and light for ``arm`` (an armature made by the importer).

    Returns what was drawn: ``frames`` (scene frames), ``keyframes``, ``camera`` and the
    world-space ``joints`` [F, J, 3] of each drawn frame.
    """
    from .importer import skeleton_tables

    scene = context.scene
    if arm is None or arm.type != "ARMATURE":
        raise ValueError("render like the paper: select an armature imported from an ikmo motion")
    tables = skeleton_tables()
    if arm.get("ikmo_skeleton") not in tables:
        raise ValueError(f"{arm.name}: not an armature imported from an ikmo motion (no ikmo_skeleton property)")
    table = tables[arm["ikmo_skeleton"]]
    total = int(arm["ikmo_frames"])
    keys = [int(k) for k in arm.get("ikmo_keyframes", [])]
    names = list(table["joint_names"])
    parents = list(table["parents"])
    head = names.index("head") if "head" in names else None

    coll = _clear_collection(scene)
    start = 1  # the importer keys motion frame i on scene frame i + 1
    drawn = choose_frames(total, keys, ghosts)
    all_pos = []
    for f in drawn:
        pos = joint_positions(scene, arm, names, start + f)
        all_pos.append(pos)
        is_key = f in keys
        rgba = KEYFRAME_RGBA if is_key else (*GHOST_RGB, ghost_alpha(f, total))
        mat = _material(f"ikmo_{'key' if is_key else 'ghost'}_{f:04d}", rgba)
        mesh = _stick_mesh(f"ikmo_pose_{f:04d}", pos, parents, head)
        mesh.materials.append(mat)
        obj = bpy.data.objects.new(f"ikmo_pose_{f:04d}", mesh)
        obj["ikmo_frame"] = start + f
        coll.objects.link(obj)
    all_pos = np.array(all_pos)
    scene.frame_set(start + drawn[-1])

    # Extent: the drawn poses and the paths that belong to this armature.
    pts = [all_pos.reshape(-1, 3)]
    for obj in scene.objects:
        if obj.get("ikmo_armature") == arm.name and obj.type == "CURVE":
            for spline in obj.data.splines:
                co = np.array([tuple(obj.matrix_world @ Vector(p.co[:3])) for p in spline.points])
                pts.append(co)
    pts = np.concatenate(pts)
    lo, hi = pts.min(0), pts.max(0)
    lo[2] = 0.0

    # Ground: a checker plane well past the motion.
    size = float(max(hi[0] - lo[0], hi[1] - lo[1])) + 60.0  # reaches past the horizon of the default view
    ground_mesh = bpy.data.meshes.new("ikmo_ground")
    bm = bmesh.new()
    bmesh.ops.create_grid(bm, x_segments=1, y_segments=1, size=size / 2)
    bm.to_mesh(ground_mesh)
    bm.free()
    ground_mesh.materials.append(_ground_material())
    ground = bpy.data.objects.new("ikmo_ground", ground_mesh)
    ground.location = (float(lo[0] + hi[0]) / 2, float(lo[1] + hi[1]) / 2, 0.0)
    coll.objects.link(ground)

    # Camera: the matplotlib figure's view direction, far enough that the bounding sphere fits.
    cam_data = bpy.data.cameras.new("ikmo_camera")
    cam_data.lens = 50.0
    cam = bpy.data.objects.new("ikmo_camera", cam_data)
    coll.objects.link(cam)
    centre = (lo + hi) / 2
    el, az = math.radians(elevation_deg), math.radians(azimuth_deg)
    back = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])  # scene -> camera
    right = np.cross(np.array([0.0, 0.0, 1.0]), back)
    right /= np.linalg.norm(right)
    up = np.cross(back, right)
    w, h = int(resolution[0]), int(resolution[1])
    cam_data.sensor_fit = "HORIZONTAL" if w >= h else "VERTICAL"
    half = math.atan(cam_data.sensor_width / (2 * cam_data.lens))  # along the fitted side
    tan_x = math.tan(half) if w >= h else math.tan(half) * w / h
    tan_y = math.tan(half) * h / w if w >= h else math.tan(half)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]) - centre
    # Each corner must fit: |x| <= (d - s) tan_x and |y| <= (d - s) tan_y, s = its offset towards the camera.
    s_back = corners @ back
    need = np.maximum(np.abs(corners @ right) / tan_x, np.abs(corners @ up) / tan_y) + s_back
    distance = 1.08 * float(need.max()) + 0.3
    direction = Vector(back.tolist())
    cam.location = Vector(centre.tolist()) + direction * distance
    cam.rotation_euler = (-direction).to_track_quat("-Z", "Y").to_euler()
    cam_data.clip_end = distance + float(np.linalg.norm(hi - lo)) + size
    scene.camera = cam

    sun_data = bpy.data.lights.new("ikmo_sun", type="SUN")
    sun_data.energy = 2.2
    sun_data.angle = math.radians(8.0)
    sun = bpy.data.objects.new("ikmo_sun", sun_data)
    sun.rotation_euler = (math.radians(35.0), math.radians(10.0), math.radians(-30.0))
    coll.objects.link(sun)

    world = scene.world or bpy.data.worlds.new("ikmo_world")
    scene.world = world
    world.use_nodes = True
    bg = world.node_tree.nodes.get("Background")
    if bg is not None:
        bg.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
        bg.inputs["Strength"].default_value = 0.45

    render = scene.render
    render.engine = engine
    render.resolution_x, render.resolution_y = w, h
    render.resolution_percentage = 100
    render.film_transparent = False
    render.image_settings.file_format = "PNG"
    render.image_settings.color_mode = "RGB"
    scene.view_settings.view_transform = "Standard"  # colours as given, like the matplotlib figure
    scene.view_settings.look = "None"
    if engine == "CYCLES":
        scene.cycles.device = "CPU"
        scene.cycles.samples = int(samples)
        scene.cycles.use_denoising = False
        scene.cycles.max_bounces = 4
    elif hasattr(scene, "eevee"):
        scene.eevee.taa_render_samples = int(samples)
    return {"frames": [start + f for f in drawn], "keyframes": [start + k for k in keys], "camera": cam, "joints": all_pos}


def render_png(scene: bpy.types.Scene, filepath: str | os.PathLike) -> Path:
    """Render the scene's camera view to ``filepath`` (PNG) without ever leaving a half-written file."""
    target = Path(bpy.path.abspath(str(filepath)))
    if target.suffix.lower() != ".png":
        target = target.with_suffix(".png")
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=".png", dir=target.parent)
    os.close(fd)
    old = scene.render.filepath
    try:
        scene.render.filepath = tmp
        scene.render.use_file_extension = False
        bpy.ops.render.render(write_still=True, scene=scene.name)
        os.replace(tmp, target)
    finally:
        scene.render.filepath = old
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target
