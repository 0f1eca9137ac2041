"""The add-on's Generate panel in real Blender (the ``bpy`` wheel, headless), against a real
``ikmo serve`` and the ``ikmo`` command: a 24 fps scene with a Bezier circle as the path and an
armature keyed at two frames; the imported result follows the circle, strikes the keyed poses
at their frames and has the scene's frame rate and range. Bad scenes are reported, not raised.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from ikmo.export import build_addon
from ikmo.export.blender_addon import ADDON_NAME
from ikmo.motion_file import MotionFile
from ikmo.skeleton import HUMANML3D

from .test_blender_addon import HAS_BPY, from_blender

pytestmark = [pytest.mark.blender, pytest.mark.skipif(not HAS_BPY, reason="needs Blender as a Python module: pip install 'bpy==4.5.*' (Python 3.11)")]

RADIUS = 1.5
KEYED = (25, 97)  # scene frames at 24 fps: model frames 20 and 80
SCENE_END = 121  # 5 s at 24 fps: 101 model frames

DRIVER = textwrap.dedent(
    r'''
    import json, sys, time
    import numpy as np
    import bpy

    job = json.load(open(sys.argv[1]))
    out = {}
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert bpy.ops.preferences.addon_install(filepath=job["zip"], overwrite=True) == {"FINISHED"}
    assert bpy.ops.preferences.addon_enable(module=job["addon"]) == {"FINISHED"}
    from importlib import import_module
    gen = import_module(job["addon"] + ".generate")
    importer = import_module(job["addon"] + ".importer")
    scene = bpy.context.scene

    # The keyed armature: ikmo's bones from a real motion, keys kept at two frames only.
    src = importer.import_motion(bpy.context, job["real"], name="source")
    for fc in gen._action_fcurves(src.animation_data.action, src.animation_data):
        points = fc.keyframe_points
        for i in reversed(range(len(points))):
            if round(points[i].co[0]) not in job["keyed"]:
                points.remove(points[i])
    scene.render.fps, scene.render.fps_base = 24, 1.0
    scene.frame_start, scene.frame_end = 1, job["end"]
    bpy.ops.curve.primitive_bezier_circle_add(radius=job["radius"], location=(0, 0, 0))
    curve = bpy.context.active_object
    settings = scene.ikmo_generate
    settings.prompt = "a person walks in a circle"
    settings.path, settings.armature = curve, src
    settings.steps, settings.seed = job["steps"], 3

    def world_joints(arm, frames):
        names = job["names"]
        res = []
        for f in frames:
            scene.frame_set(f)
            m = np.array(arm.matrix_world)
            res.append([list(m[:3, :3] @ np.array(arm.pose.bones[n].head) + m[:3, 3]) for n in names])
        return res

    out["source_keyed"] = world_joints(src, job["keyed"])
    request = gen.build_request(bpy.context, settings)
    out["request"] = {"length": request.spec["length"], "frames": [k["frame"] for k in request.spec["keyframes"]],
                      "points": request.spec["trajectory"]["points"], "notes": request.notes}

    # A curve with an evaluation-time animation: the whole path by scene frame 61, then still.
    data = curve.data
    data.eval_time = 0.0
    data.keyframe_insert("eval_time", frame=1)
    data.eval_time = data.path_duration
    data.keyframe_insert("eval_time", frame=61)
    timed = gen.build_request(bpy.context, settings)
    out["timed"] = {"points": timed.spec["trajectory"]["points"], "notes": timed.notes}
    data.animation_data_clear()

    # The job on its worker thread, polled as the panel's timer does.
    job_obj = gen.GenerateJob(request, job["server"], "ikmo").start()
    seen = []
    while not job_obj.finished:
        seen.append(job_obj.progress)
        time.sleep(0.05)
    out["polled"] = {"state": job_obj.state, "message": job_obj.message, "via": job_obj.via, "progress": seen + [job_obj.progress]}

    def run(label, **changes):
        for k, v in changes.items():
            setattr(settings, k, v)
        before = {o.name for o in bpy.data.objects}
        try:
            result = bpy.ops.ikmo.generate(wait=True)
        except RuntimeError as e:  # a script's call of an operator that reported an error
            result = {"CANCELLED"}
            print("reported:", e)
        made = [o for o in bpy.data.objects if o.name not in before and o.type == "ARMATURE"]
        entry = {"result": sorted(result), "status": settings.status, "made": [o.name for o in made]}
        if made:
            arm = made[0]
            action = arm.animation_data.action
            entry["frame_range"] = list(action.frame_range)
            entry["joints"] = world_joints(arm, list(range(1, job["end"] + 1)))
            entry["markers"] = sorted(m.frame for m in scene.timeline_markers if m.name.startswith("key"))
            entry["via"] = arm.get("ikmo_generated_via")
        out[label] = entry

    run("server", server=job["server"])
    run("command", server=job["closed"], command=job["ikmo"], steps=job["steps"])
    item = settings.images.add()
    item.frame, item.filepath = 60, job["broken"]
    run("server_error", server=job["server"])
    settings.images.clear()
    run("no_server_no_command", server=job["closed"], command="/nonexistent/ikmo")
    scene.frame_end = 400
    run("too_long", server=job["server"])
    scene.frame_end = job["end"]
    run("empty_prompt", prompt="  ")
    json.dump(out, open(sys.argv[2], "w"))
    '''
)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def blender_generate(tmp_path_factory, request):
    shared = request.getfixturevalue("shared")
    with np.load(shared / "reference" / "parity-public.npz") as z:
        real = z["real_joints"]
    tmp = tmp_path_factory.mktemp("blender_gen")
    MotionFile(joints=real).save(tmp / "real.npz")
    (tmp / "broken.jpg").write_text("not a picture")
    port = _free_port()
    server = subprocess.Popen([sys.executable, "-m", "ikmo.cli", "serve", "--port", str(port), "--quiet"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)  # fmt: skip
    url = f"http://127.0.0.1:{port}"
    try:
        from ikmo.serve import ServeClient, ServerError

        deadline = time.time() + 120
        while True:
            try:
                ServeClient(url, timeout=2).health()
                break
            except ServerError:
                assert server.poll() is None and time.time() < deadline, server.stderr.read() if server.stderr else ""
                time.sleep(0.2)
        ikmo = shutil.which("ikmo") or str(Path(sys.executable).with_name("ikmo"))
        job = {"zip": str(build_addon(tmp / "addon.zip")), "addon": ADDON_NAME, "real": str(tmp / "real.npz"),
               "keyed": list(KEYED), "end": SCENE_END, "radius": RADIUS, "steps": 10, "server": url,
               "closed": f"http://127.0.0.1:{_free_port()}", "broken": str(tmp / "broken.jpg"), "ikmo": ikmo, "names": list(HUMANML3D.joint_names)}  # fmt: skip
        (tmp / "job.json").write_text(json.dumps(job))
        (tmp / "driver.py").write_text(DRIVER)
        env = {**os.environ, "BLENDER_USER_SCRIPTS": str(tmp / "user_scripts"), "BLENDER_USER_CONFIG": str(tmp / "user_config")}
        proc = subprocess.run([sys.executable, str(tmp / "driver.py"), str(tmp / "job.json"), str(tmp / "out.json")],
                              env=env, capture_output=True, text=True, timeout=900)  # fmt: skip
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
        return {"out": json.loads((tmp / "out.json").read_text()), "real": real}
    finally:
        server.terminate()
        server.wait(30)


def test_request_maps_the_scene_to_model_frames(blender_generate) -> None:
    req = blender_generate["out"]["request"]
    assert req["length"] == 101  # 120 frames at 24 fps = 5 s = 100 intervals at 20 fps
    assert req["frames"] == [20, 80]
    points = np.array(req["points"])  # in the model's frame: from the origin, first towards +Z
    assert points.shape == (101, 2)
    assert np.abs(points[0]).max() < 1e-6 and points[3, 1] > 0.1 and abs(points[3, 0]) < 0.02
    centre = points.mean(axis=0)
    assert np.abs(np.linalg.norm(points - centre, axis=1) - RADIUS).max() < 0.02  # a circle (Bezier: within 0.03 %)
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    assert steps.max() / steps.min() < 1.1  # timed uniformly along the curve
    assert any("24 fps" in n for n in req["notes"])


def test_an_animated_evaluation_time_times_the_path(blender_generate) -> None:
    timed = blender_generate["out"]["timed"]
    points = np.array(timed["points"])
    uniform = np.array(blender_generate["out"]["request"]["points"])
    assert any("evaluation-time animation" in n for n in timed["notes"])
    # Scene frame 61 is model frame 50: the circle is closed there and the pelvis stays put after.
    assert np.linalg.norm(points[50] - points[0]) < 0.02 and np.abs(points[50:] - points[50]).max() < 1e-4
    assert np.linalg.norm(points[25] - uniform[50]) < 0.3  # half-way round by frame 25 (eased, so roughly)


def test_the_worker_thread_reports_progress(blender_generate) -> None:
    polled = blender_generate["out"]["polled"]
    assert polled["state"] == "done", polled["message"]
    assert polled["via"].startswith("ikmo serve")
    progress = polled["progress"]
    assert progress == sorted(progress) and progress[-1] == 1.0 and any(0 < p < 1 for p in progress)


@pytest.mark.parametrize("route", ["server", "command"])
def test_the_imported_motion_follows_the_curve_and_the_keyed_poses(blender_generate, route) -> None:
    entry = blender_generate["out"][route]
    assert entry["result"] == ["FINISHED"], entry["status"]
    assert ("ikmo serve" if route == "server" else "ikmo command") in entry["via"]
    assert entry["frame_range"] == [1.0, float(SCENE_END)]  # resampled to the scene's 24 fps, from its first frame
    assert entry["markers"] == list(KEYED)
    joints = from_blender(np.array(entry["joints"]))  # [121, 22, 3], motion axes
    pelvis = joints[:, 0, [0, 2]]
    off_path = np.abs(np.linalg.norm(pelvis, axis=1) - RADIUS)
    print(f"{route}: pelvis off the circle mean {100 * off_path.mean():.2f} cm, max {100 * off_path.max():.2f} cm")
    assert off_path.max() < 0.03  # on the path, between model frames too
    source = from_blender(np.array(blender_generate["out"]["source_keyed"]))
    for i, f in enumerate(KEYED):
        # The keyed pose, facing as keyed, moved onto the path (Align): pelvis-relative joints.
        got, want = joints[f - 1] - joints[f - 1, :1], source[i] - source[i, :1]
        err = np.linalg.norm(got - want, axis=-1)
        print(f"{route}: keyed frame {f}: joints off mean {100 * err.mean():.2f} cm, max {100 * err.max():.2f} cm")
        assert err.max() < 0.03, (route, f, err.mean(), err.max())  # every joint within 3 cm


def test_the_server_and_the_command_give_the_same_joints(blender_generate) -> None:
    out = blender_generate["out"]
    a, b = np.array(out["server"]["joints"]), np.array(out["command"]["joints"])
    print(f"server vs command: max {np.abs(a - b).max():.2e} m")
    assert np.abs(a - b).max() < 1e-3  # same seed and steps: to a millimetre


def test_a_server_error_shows_in_the_report(blender_generate) -> None:
    entry = blender_generate["out"]["server_error"]
    assert entry["result"] == ["CANCELLED"] and not entry["made"]
    assert "ikmo serve" in entry["status"] and "broken.jpg" in entry["status"] and "not an image" in entry["status"]


def test_bad_scenes_are_reported_and_import_nothing(blender_generate) -> None:
    out = blender_generate["out"]
    for label, words in (("no_server_no_command", "ikmo serve"), ("too_long", "at most 9.8 s"), ("empty_prompt", "prompt")):
        entry = out[label]
        assert entry["result"] == ["CANCELLED"] and not entry["made"], label
        assert words in entry["status"], entry
