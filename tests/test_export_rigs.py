"""Exports on named rigs, read back by Blender's own importers (the ``bpy`` wheel, headless):
for each rig the BVH's rest pose is left/right symmetric, and the BVH, the glTF and the FBX
(written through Blender's exporter) all move their joints to the finished motion's to 1 cm."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from ikmo.export import fit_motion, write_bvh, write_glb
from ikmo.export.fbx import write_fbx
from ikmo.export.rig import mirror_pairs
from ikmo.export.rigs import RIGS
from ikmo.motion_file import MotionFile

from .test_blender_addon import HAS_BPY, from_blender
from .test_export_rig import TOL_M

RIG_NAMES = tuple(RIGS)

DRIVER = textwrap.dedent(
    r'''
    import json, sys
    import numpy as np
    import bpy

    job = json.load(open(sys.argv[1]))
    out = {}
    for item in job["files"]:
        bpy.ops.wm.read_factory_settings(use_empty=True)
        bpy.context.scene.render.fps = item["fps"]  # glTF keys are seconds: frames at the motion's rate
        path, kind = item["path"], item["kind"]
        if kind == "bvh":
            bpy.ops.import_anim.bvh(filepath=path, update_scene_fps=True, global_scale=item["scale"],
                                    axis_up=item["up"], axis_forward=item["forward"])
        elif kind == "glb":
            bpy.ops.import_scene.gltf(filepath=path)
        else:
            bpy.ops.import_scene.fbx(filepath=path, automatic_bone_orientation=False)
        arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
        start, end = (int(round(x)) for x in arm.animation_data.action.frame_range)
        rest = {b.name: list(arm.matrix_world @ b.head_local) for b in arm.data.bones}
        frames = []
        for f in range(start, start + item["frames"]):
            bpy.context.scene.frame_set(f)
            m = arm.matrix_world
            frames.append([list(m @ arm.pose.bones[n].head) for n in item["names"]])
        out[item["label"]] = {"rest": rest, "positions": frames, "range": [start, end]}
    json.dump(out, open(sys.argv[2], "w"))
    '''
)


@pytest.fixture(scope="module")
def motion(shared) -> MotionFile:
    """A real motion (80 frames of the shared parity clip)."""
    with np.load(shared / "reference" / "parity-public.npz") as z:
        return MotionFile(joints=z["real_joints"][:80])


def test_every_rig_fits_the_motion_to_a_centimetre_with_a_symmetric_rest(motion) -> None:
    for name in RIG_NAMES:
        fitted = fit_motion(motion, rig=name)
        assert fitted.errors().max() < TOL_M, name
        offsets = fitted.file_rig().offsets / RIGS[name].units_per_metre
        side = 0  # the sideways axis is x in every rig's file axes (Y up and Z up alike)
        for left, right in mirror_pairs(fitted.rig.skeleton.joint_names):
            mirrored = offsets[right].copy()
            mirrored[side] *= -1
            assert np.abs(offsets[left] - mirrored).max() < 1e-9, (name, left, right)


def test_named_rigs_use_their_names_units_and_axes(motion, tmp_path) -> None:
    write_bvh(motion, tmp_path / "m.bvh", rig="mixamo")
    text = (tmp_path / "m.bvh").read_text()
    assert "ROOT mixamorig:Hips" in text and "JOINT mixamorig:LeftUpLeg" in text
    hips = [float(v) for v in text.split("JOINT mixamorig:LeftUpLeg")[1].split("OFFSET")[1].split("\n")[0].split()]
    assert 5 < np.linalg.norm(hips) < 15  # centimetres
    ue5 = fit_motion(motion, rig="ue5").file_rig()
    assert ue5.skeleton.joint_names[:3] == ("pelvis", "thigh_l", "thigh_r")
    assert ue5.root_positions[:, 2].mean() > 50  # Z up, centimetres: the pelvis ~ 90 cm up
    names = ue5.skeleton.joint_names
    arm = ue5.offsets[names.index("lowerarm_l")]
    assert np.degrees(np.arctan2(-arm[2], arm[0])) == pytest.approx(45, abs=1)  # A-pose: the upper arm 45° down
    with pytest.raises(ValueError, match="rig"):
        fit_motion(motion, rig="maya")


@pytest.mark.blender
@pytest.mark.skipif(not HAS_BPY, reason="needs Blender as a Python module: pip install 'bpy==4.5.*' (Python 3.11)")
def test_blender_reads_every_rig_as_written(motion, tmp_path) -> None:
    files = []
    for name in RIG_NAMES:
        rig = RIGS[name]
        fitted = fit_motion(motion, rig=name)
        common = {"names": list(fitted.rig.skeleton.joint_names), "frames": motion.frames, "rig": name, "fps": round(motion.fps)}
        write_bvh(fitted, tmp_path / f"{name}.bvh")
        write_glb(fitted, tmp_path / f"{name}.glb")
        write_fbx(fitted, tmp_path / f"{name}.fbx")
        files += [
            {**common, "label": f"{name}.bvh", "kind": "bvh", "path": str(tmp_path / f"{name}.bvh"), "scale": 1 / rig.units_per_metre,
             "up": rig.up.upper(), "forward": "Y" if rig.up == "z" else "-Z"},
            {**common, "label": f"{name}.glb", "kind": "glb", "path": str(tmp_path / f"{name}.glb")},
            {**common, "label": f"{name}.fbx", "kind": "fbx", "path": str(tmp_path / f"{name}.fbx")},
        ]  # fmt: skip
    (tmp_path / "job.json").write_text(json.dumps({"files": files}))
    (tmp_path / "driver.py").write_text(DRIVER)
    env = {**os.environ, "BLENDER_USER_SCRIPTS": str(tmp_path / "us"), "BLENDER_USER_CONFIG": str(tmp_path / "uc")}
    proc = subprocess.run([sys.executable, str(tmp_path / "driver.py"), str(tmp_path / "job.json"), str(tmp_path / "out.json")],
                          env=env, capture_output=True, text=True, timeout=900)  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    out = json.loads((tmp_path / "out.json").read_text())
    failures = []
    for item in files:
        got = out[item["label"]]
        pos = from_blender(np.array(got["positions"]))
        err = np.linalg.norm(pos - motion.joints, axis=-1).max()
        if err >= TOL_M:
            failures.append(f"{item['label']}: joints off by up to {100 * err:.2f} cm")
        if item["kind"] == "bvh":
            rest = {k: from_blender(np.array(v)) for k, v in got["rest"].items()}
            for left, right in mirror_pairs(item["names"]):
                a, b = rest[item["names"][left]], rest[item["names"][right]]
                pelvis = rest[item["names"][0]]
                da, db = a - pelvis, b - pelvis
                if np.abs(da - db * [-1, 1, 1]).max() >= 0.01:
                    failures.append(f"{item['label']}: rest {item['names'][left]} / {item['names'][right]} not mirrored")
    assert not failures, "\n".join(failures)
