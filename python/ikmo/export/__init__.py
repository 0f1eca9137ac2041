"""Deliver a motion to other tools: BVH, glTF 2.0 (GLB) and the Blender add-on.

Every exporter fits one fixed skeleton with per-joint rotations to the joint positions
(:mod:`ikmo.export.rig`), because HumanML3D's stored rotations are not parent-relative.
Heavy modules load on first use so that ``import ikmo.export`` (and the CLI) stays cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {
    "FittedMotion": "ikmo.export.common",
    "fit_motion": "ikmo.export.common",
    "export_motion": "ikmo.export.common",
    "bvh_text": "ikmo.export.bvh",
    "write_bvh": "ikmo.export.bvh",
    "glb_bytes": "ikmo.export.gltf",
    "write_glb": "ikmo.export.gltf",
    "build_addon": "ikmo.export.blender_addon",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'ikmo.export' has no attribute {name!r}")
