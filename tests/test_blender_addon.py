"""The Blender add-on, in real Blender (the ``bpy`` wheel, headless): install the zip, import motions,
check bones, frames and world-space joints, render the paper scene and check the picture; and
read ikmo's BVH and GLB back with Blender's own importers.

Blender runs in a child process (``bpy`` can be imported once per process and keeps global state;
its user folders point into the test's temporary directory).
"""

from __future__ import annotations

import ast
import importlib.util
import json
import os
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest
from matplotlib.colors import rgb_to_hsv
from matplotlib.image import imread

from ikmo.export import build_addon, fit_motion, write_bvh, write_glb
from ikmo.export.blender_addon import ADDON_NAME, skeleton_tables
from ikmo.motion_file import MotionFile
from ikmo.skeleton import HUMANML3D, KIT

from .test_export_rig import TOL_M, smooth_noise

HAS_BPY = importlib.util.find_spec("bpy") is not None
needs_bpy = pytest.mark.skipif(not HAS_BPY, reason="needs Blender as a Python module: pip install 'bpy==4.5.*' (Python 3.11)")

# Blender is Z up: (x, y, z) of a motion is (x, -z, y) in Blender, so back is (x, z, -y).
def from_blender(p: np.ndarray) -> np.ndarray:
    return np.stack([p[..., 0], p[..., 2], -p[..., 1]], axis=-1)


DRIVER = textwrap.dedent(
    r'''
    import json, sys, time
    import numpy as np
    import bpy
    from bpy_extras.object_utils import world_to_camera_view

    job = json.load(open(sys.argv[1]))
    out = {}
    bpy.ops.wm.read_factory_settings(use_empty=True)
    t0 = time.time()
    assert bpy.ops.preferences.addon_install(filepath=job["zip"], overwrite=True) == {"FINISHED"}
    assert bpy.ops.preferences.addon_enable(module=job["addon"]) == {"FINISHED"}
    import addon_utils
    mod = sys.modules[job["addon"]]
    out["installed_at"] = mod.__file__
    out["install_s"] = time.time() - t0

    def positions(arm, names, frames):
        scene = bpy.context.scene
        res = []
        for f in frames:
            scene.frame_set(f)
            res.append([list(arm.matrix_world @ arm.pose.bones[n].head) for n in names])
        return res

    def armature_report(arm, names):
        scene = bpy.context.scene
        ad = arm.animation_data
        fcurves = []
        action = ad.action
        if hasattr(action, "layers") and len(action.layers):
            fcurves = list(action.layers[0].strips[0].channelbag(ad.action_slot).fcurves)
        else:
            fcurves = list(action.fcurves)
        return {
            "bones": [b.name for b in arm.data.bones],
            "frame_start": scene.frame_start, "frame_end": scene.frame_end,
            "fps": scene.render.fps / scene.render.fps_base,
            "fcurves": len(fcurves), "keys_per_fcurve": sorted({len(fc.keyframe_points) for fc in fcurves}),
            "key_frames": sorted({int(round(k.co[0])) for fc in fcurves for k in fc.keyframe_points}),
        }

    for item in job["motions"]:
        names = item.get("names", job["names"])
        t0 = time.time()
        assert bpy.ops.import_anim.ikmo_npz(filepath=item["path"]) == {"FINISHED"}
        arm = bpy.context.active_object
        rep = armature_report(arm, names)
        rep["skeleton"] = arm["ikmo_skeleton"]
        rep["import_s"] = time.time() - t0
        rep["positions"] = positions(arm, names, range(1, rep["frame_end"] + 1))
        rep["markers"] = sorted(m.frame for m in bpy.context.scene.timeline_markers if m.name.startswith("key"))
        rep["curves"] = {o.name: [[list(p.co[:3]) for p in s.points] for s in o.data.splines]
                         for o in bpy.data.objects if o.type == "CURVE" and o.get("ikmo_armature") == arm.name}
        out[item["name"]] = rep
        if item.get("render"):
            for o in bpy.context.view_layer.objects:
                o.hide_render = o.get("ikmo_armature") not in (None, arm.name) or (o.type == "ARMATURE" and o != arm)
            bpy.context.view_layer.objects.active = arm
            t0 = time.time()
            r = bpy.ops.ikmo.render_paper(filepath=item["render"], resolution_x=job["res"][0], resolution_y=job["res"][1],
                                          samples=job["samples"], ghosts=8)
            assert r == {"FINISHED"}, r
            scene = bpy.context.scene
            cam = scene.camera
            ghosts = sorted(o["ikmo_frame"] for o in bpy.data.collections["ikmo paper render"].objects if "ikmo_frame" in o)
            def project(points):
                from mathutils import Vector
                res = []
                for p in points:
                    v = world_to_camera_view(scene, cam, Vector(p))
                    res.append([v.x, v.y, v.z])
                return res
            keys = rep["markers"]
            rep["render_s"] = time.time() - t0
            rep["ghost_frames"] = ghosts
            rep["key_proj"] = [project(rep["positions"][k - 1]) for k in keys]
            rep["traj_proj"] = [project(s) for s in rep["curves"].get("ikmo_trajectory", [])]
            for o in list(bpy.context.scene.objects):
                o.hide_render = False

    for kind in ("bvh", "glb"):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        scene = bpy.context.scene
        scene.render.fps = 20
        if kind == "bvh":
            assert bpy.ops.import_anim.bvh(filepath=job["bvh"], update_scene_fps=True) == {"FINISHED"}
        else:
            assert bpy.ops.import_scene.gltf(filepath=job["glb"]) == {"FINISHED"}
        names = job["names"]
        arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
        start, end = (int(round(x)) for x in arm.animation_data.action.frame_range)
        out[kind] = {"bones": [b.name for b in arm.data.bones], "range": [start, end],
                     "positions": positions(arm, names, range(start, end + 1))}
    json.dump(out, open(sys.argv[2], "w"))
    '''
)


@pytest.fixture(scope="module")
def blender_run(tmp_path_factory, request):
    """One Blender session doing everything the tests below check."""
    if not HAS_BPY:
        pytest.skip("needs Blender as a Python module: pip install 'bpy==4.5.*' (Python 3.11)")
    shared = request.getfixturevalue("shared")
    with np.load(shared / "reference" / "parity-public.npz") as z:
        real = z["real_joints"]
        kit = z["joints21"][0]  # a KIT motion, millimetres
    tmp = tmp_path_factory.mktemp("blender")
    keys = np.zeros(170, bool)
    keys[[40, 110, 169]] = True
    traj = real[:, 0].copy()
    traj[:, 1] = 0.0
    real_motion = MotionFile(joints=real, traj=traj, traj_mask=np.ones(170, bool), poses=real, pose_mask=keys, text="walks")
    noisy = real + smooth_noise(np.random.default_rng(7), real.shape, 0.01).astype(np.float32)
    real_motion.save(tmp / "real.npz")
    MotionFile(joints=noisy).save(tmp / "noisy.npz")
    MotionFile(joints=kit, skeleton="kit", fps=12.5).save(tmp / "kit.npz")
    write_bvh(real_motion, tmp / "real.bvh")
    write_glb(real_motion, tmp / "real.glb")
    zip_path = build_addon(tmp / "ikmo_blender.zip")
    job = {
        "zip": str(zip_path), "addon": ADDON_NAME, "names": list(HUMANML3D.joint_names),
        "bvh": str(tmp / "real.bvh"), "glb": str(tmp / "real.glb"), "res": [320, 180], "samples": 8,
        "motions": [{"name": "real", "path": str(tmp / "real.npz"), "render": str(tmp / "paper.png")},
                    {"name": "noisy", "path": str(tmp / "noisy.npz")},
                    {"name": "kit", "path": str(tmp / "kit.npz"), "names": list(KIT.joint_names)}],
    }
    (tmp / "job.json").write_text(json.dumps(job))
    (tmp / "driver.py").write_text(DRIVER)
    env = {**os.environ, "BLENDER_USER_SCRIPTS": str(tmp / "user_scripts"), "BLENDER_USER_CONFIG": str(tmp / "user_config")}
    proc = subprocess.run([sys.executable, str(tmp / "driver.py"), str(tmp / "job.json"), str(tmp / "out.json")],
                          env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    out = json.loads((tmp / "out.json").read_text())
    return {"out": out, "tmp": tmp, "real": real, "noisy": noisy, "kit": kit, "traj": traj}


def test_addon_zip_contents(tmp_path):
    path = build_addon(tmp_path / "addon.zip")
    with zipfile.ZipFile(path) as z:
        names = set(z.namelist())
        assert {f"{ADDON_NAME}/{f}" for f in ("__init__.py", "importer.py", "paper_render.py", "rig.py", "skeletons.json")} <= names
        assert not any("__pycache__" in n for n in names)
        tables = json.loads(z.read(f"{ADDON_NAME}/skeletons.json"))
        assert tables == json.loads(json.dumps(skeleton_tables()))
        assert tables["humanml3d"]["parents"] == list(HUMANML3D.parents)
        tree = ast.parse(z.read(f"{ADDON_NAME}/rig.py").decode())
        imported = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        imported |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
        assert imported <= {"__future__", "collections", "dataclasses", "numpy"}, imported  # runs in Blender without ikmo
        assert "bl_info" in z.read(f"{ADDON_NAME}/__init__.py").decode()


@pytest.mark.blender
@needs_bpy
def test_addon_installs_and_imports_every_frame(blender_run):
    out = blender_run["out"]
    assert Path(out["installed_at"]).is_relative_to(blender_run["tmp"])  # into the test's user folder
    rep = out["real"]
    assert len(rep["bones"]) == 22
    assert set(rep["bones"]) == set(HUMANML3D.joint_names)
    assert (rep["frame_start"], rep["frame_end"], rep["fps"]) == (1, 170, 20.0)
    assert rep["fcurves"] == 22 * 4 + 3  # a quaternion per bone, the root's location
    assert rep["keys_per_fcurve"] == [170]
    assert rep["key_frames"] == list(range(1, 171))
    assert rep["markers"] == [41, 111, 170]


@pytest.mark.blender
@needs_bpy
@pytest.mark.parametrize("name", ["real", "noisy"])
def test_world_joint_positions(blender_run, name):
    rep = blender_run["out"][name]
    joints = blender_run[name]
    pos = from_blender(np.array(rep["positions"]))
    assert pos.shape == joints.shape
    # Blender plays exactly the fitted skeleton ...
    np.testing.assert_allclose(pos, fit_motion(joints, symmetric=False).rig.joint_positions(), atol=1e-4)  # the importer's fit
    err = np.linalg.norm(pos - joints, axis=-1)
    if name == "real":  # ... which, for a real motion, is the source within 1 cm on every frame.
        assert err.max() < min(TOL_M, 1e-4), f"max {err.max():.2e} m"
    else:
        assert err.mean() < 0.02


@pytest.mark.blender
@needs_bpy
def test_kit_motion_is_imported_in_metres(blender_run):
    rep = blender_run["out"]["kit"]
    assert rep["skeleton"] == "kit"
    assert len(rep["bones"]) == 21
    assert rep["fps"] == pytest.approx(12.5)
    assert rep["frame_end"] == 196
    pos = from_blender(np.array(rep["positions"]))
    fitted = fit_motion(MotionFile(joints=blender_run["kit"], skeleton="kit", fps=12.5), symmetric=False)
    np.testing.assert_allclose(pos, fitted.rig.joint_positions(), atol=1e-4)


@pytest.mark.blender
@needs_bpy
def test_trajectory_curves(blender_run):
    curves = blender_run["out"]["real"]["curves"]
    assert set(curves) == {"ikmo_root_path", "ikmo_trajectory"}
    (target,) = curves["ikmo_trajectory"]
    target = np.array(target)
    assert target.shape == (170, 3)
    assert np.abs(target[:, 2]).max() < 0.01  # on the ground
    np.testing.assert_allclose(from_blender(target)[:, [0, 2]], blender_run["traj"][:, [0, 2]], atol=1e-5)


@pytest.mark.blender
@needs_bpy
@pytest.mark.parametrize("kind", ["bvh", "glb"])
def test_blender_reads_ikmo_bvh_and_glb(blender_run, kind):
    rep = blender_run["out"][kind]
    assert len(rep["bones"]) == 22
    assert set(rep["bones"]) == set(HUMANML3D.joint_names)
    assert rep["range"][1] - rep["range"][0] == 169
    pos = from_blender(np.array(rep["positions"]))
    err = np.linalg.norm(pos - blender_run["real"], axis=-1)
    assert err.max() < TOL_M, f"{kind}: max {err.max():.2e} m"  # the exports' symmetric rest pose costs a few mm


def _pixel_hsv(img: np.ndarray, proj: list[list[float]], radius: int = 2) -> list[np.ndarray]:
    """HSV of the pixels around each projected point that is inside the frame and in front of the camera."""
    h, w = img.shape[:2]
    hsv = rgb_to_hsv(np.clip(img[..., :3], 0, 1))
    out = []
    for x, y, z in proj:
        if z <= 0 or not (0 <= x <= 1 and 0 <= y <= 1):
            continue
        px, py = round(x * (w - 1)), round((1 - y) * (h - 1))
        out.append(hsv[max(py - radius, 0) : py + radius + 1, max(px - radius, 0) : px + radius + 1].reshape(-1, 3))
    return out


def _is_purple(hsv: np.ndarray) -> np.ndarray:
    return (hsv[:, 0] > 0.70) & (hsv[:, 0] < 0.85) & (hsv[:, 1] > 0.2) & (hsv[:, 2] > 0.2)


def _is_green(hsv: np.ndarray) -> np.ndarray:
    return (hsv[:, 0] > 0.25) & (hsv[:, 0] < 0.45) & (hsv[:, 1] > 0.25)


@pytest.mark.blender
@needs_bpy
def test_paper_render(blender_run):
    rep = blender_run["out"]["real"]
    img = imread(blender_run["tmp"] / "paper.png")
    assert img.shape[:2] == (180, 320)
    assert [k for k in rep["markers"] if k in rep["ghost_frames"]] == rep["markers"]  # keyframes are drawn
    assert len(rep["ghost_frames"]) >= 8
    # Every keyframe pose is on screen, and most of its joints are purple where they project.
    for proj in rep["key_proj"]:
        assert all(0 <= x <= 1 and 0 <= y <= 1 and z > 0 for x, y, z in proj), "keyframe outside the frame"
        patches = _pixel_hsv(img, proj)
        share = np.mean([_is_purple(p).any() for p in patches])
        assert share > 0.6, f"only {share:.0%} of keyframe joints look purple"
    # The trajectory shows green along most of its length (ghosts may hide some of it).
    patches = _pixel_hsv(img, rep["traj_proj"][0][::5], radius=1)
    assert patches
    assert np.mean([_is_green(p).any() for p in patches]) > 0.5
    # Elsewhere the picture is the light ground or sky, not purple or green.
    hsv = rgb_to_hsv(np.clip(img[..., :3], 0, 1)).reshape(-1, 3)
    assert _is_purple(hsv).mean() < 0.2
    assert _is_green(hsv).mean() < 0.1
    assert np.median(hsv[:, 2]) > 0.5
