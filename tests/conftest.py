"""Shared pytest fixtures: the reference folder (skipped cleanly when absent) and seeds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ikmo.paths import shared_dir


@pytest.fixture(scope="session")
def shared() -> Path:
    """The shared reference folder; tests that need it skip with a reason when it is absent."""
    path = shared_dir()
    if path is None:
        pytest.skip("needs the shared reference folder (set IKMO_SHARED; CI always has it)")
    return path


@pytest.fixture(scope="session")
def parity(shared: Path) -> dict[str, np.ndarray]:
    """The parity vectors computed by the original HumanML3D/OmniControl code."""
    path = shared / "reference" / "parity-public.npz"
    if not path.is_file():
        pytest.skip(f"needs {path}")
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)
