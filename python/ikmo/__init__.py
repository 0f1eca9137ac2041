"""ikmo: human motion generation controlled by text, a pelvis trajectory and keyframe poses.

``IKMoPipeline`` (``ikmo.pipeline``) turns a prompt and controls into the finished motion;
``MotionSpec`` (``ikmo.spec``) is the validated request. Subpackages: ``ikmo.kinematics`` (the
Rust core's front and its torch twin), ``ikmo.data``, ``ikmo.model``, ``ikmo.diffusion``,
``ikmo.train``, ``ikmo.eval``, ``ikmo.agents``, ``ikmo.export``; the command line is ``ikmo``
(``ikmo.cli``). Importing the package is cheap: torch loads with the first of these names used.
"""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"

_LAZY = {"IKMoPipeline": "ikmo.pipeline", "GenerationOptions": "ikmo.pipeline", "MotionSpec": "ikmo.spec",
         "MotionFile": "ikmo.motion_file", "Controls": "ikmo.control"}  # fmt: skip
__all__ = ["__version__", *_LAZY]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'ikmo' has no attribute {name!r}")
