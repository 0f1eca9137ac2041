"""ikmo: human motion generation controlled by text, a pelvis trajectory and keyframe poses.

Subpackages: ``ikmo.kin`` (Rust kinematics), ``ikmo.kinematics`` (torch twin),
``ikmo.data``, ``ikmo.model``, ``ikmo.diffusion``, ``ikmo.train``, ``ikmo.eval``,
``ikmo.agents``, ``ikmo.export``; the command line is ``ikmo`` (``ikmo.cli``).
"""

__version__ = "0.1.0"
