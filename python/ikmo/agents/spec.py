"""Deprecated alias of :mod:`ikmo.spec` (the MotionSpec moved to the core in 0.2; this
module goes in the release after)."""

from __future__ import annotations

import warnings

from ikmo.spec import *  # noqa: F403

warnings.warn("ikmo.agents.spec moved to ikmo.spec", DeprecationWarning, stacklevel=2)
