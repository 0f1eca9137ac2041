"""FBX export through Blender's own FBX exporter (``bpy``, the ``blender`` extra): the BVH of the
same rig is imported into an empty Blender scene and written as FBX, so the file is what
Blender, Maya, Unreal and Unity read from Blender every day. Blender runs in a child process
(``bpy`` keeps global state and can be imported once per process)."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from ikmo.errors import IkmoError, MissingResourceError
from ikmo.export.common import FittedMotion, as_fitted
from ikmo.utils.atomic import atomic_path

_SCRIPT = r"""
import json, sys
import bpy
job = json.loads(sys.argv[1])
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_anim.bvh(filepath=job["bvh"], axis_forward=job["forward"], axis_up=job["up"], global_scale=job["scale"],
                        update_scene_fps=True, update_scene_duration=True, rotate_mode="NATIVE")
arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
arm.name = arm.data.name = job["name"]
bpy.ops.export_scene.fbx(filepath=job["fbx"], use_selection=False, object_types={"ARMATURE"}, add_leaf_bones=False,
                         bake_anim=True, bake_anim_use_all_actions=False, bake_anim_use_nla_strips=False,
                         bake_anim_simplify_factor=0.0, apply_unit_scale=True, axis_forward="-Z", axis_up="Y")
"""


def write_fbx(source: FittedMotion | Any, path: str | Path, **fit_kwargs: Any) -> FittedMotion:
    """Write the motion as FBX (atomically); needs ``bpy`` (``pip install 'ikmo[blender]'``)."""
    if importlib.util.find_spec("bpy") is None:
        raise MissingResourceError("FBX export needs Blender as a Python module: pip install 'ikmo[blender]' (bpy, Python 3.11)")
    from ikmo.export.bvh import write_bvh

    fitted = as_fitted(source, **fit_kwargs)
    path = Path(path)
    with tempfile.TemporaryDirectory() as tmp, atomic_path(path, suffix=".fbx") as out:
        bvh = Path(tmp) / "motion.bvh"
        write_bvh(fitted, bvh)
        target = fitted.target
        job = {
            "bvh": str(bvh), "fbx": str(out), "name": f"ikmo_{target.name}",
            "scale": 1.0 / target.units_per_metre,
            # The BVH's axes as Blender's importer names them: Y up facing +Z, or Z up facing -Y.
            "up": target.up.upper(), "forward": "Y" if target.up == "z" else "-Z",
        }  # fmt: skip
        proc = subprocess.run([sys.executable, "-c", _SCRIPT, json.dumps(job)], capture_output=True, text=True, timeout=600)
        if proc.returncode != 0 or not Path(out).is_file():
            raise IkmoError(f"{path}: Blender's FBX export failed: {(proc.stderr or proc.stdout).strip().splitlines()[-1:]}")
    return fitted
