"""Where ikmo looks for things it does not ship: the shared reference folder and the cache.

* ``IKMO_SHARED``: the read-only reference folder (paper, corpora, parity vectors). Default:
  ``../shared`` beside the source checkout, else ``../shared`` beside the working directory.
* ``IKMO_CACHE``: prepared datasets, built artefacts. Default ``~/.cache/ikmo``.
"""

from __future__ import annotations

import os
from pathlib import Path

from ikmo.errors import MissingResourceError

_PACKAGE_DIR = Path(__file__).resolve().parent


def source_root() -> Path | None:
    """The repository root when ikmo runs from a source checkout (editable install)."""
    root = _PACKAGE_DIR.parent.parent
    return root if (root / "Cargo.toml").is_file() and (root / "pyproject.toml").is_file() else None


def shared_dir(required: bool = False) -> Path | None:
    """The shared reference folder, or ``None`` (``required``: raise instead)."""
    candidates: list[Path] = []
    if env := os.environ.get("IKMO_SHARED"):
        candidates.append(Path(env))
    else:
        if (root := source_root()) is not None:
            candidates.append(root.parent / "shared")
        candidates.append(Path.cwd().parent / "shared")
        candidates.append(Path.cwd() / "shared")
    for c in candidates:
        if c.is_dir():
            return c.resolve()
    if required:
        looked = ", ".join(str(c) for c in candidates)
        raise MissingResourceError(f"the shared reference folder was not found (looked in {looked}); set IKMO_SHARED")
    return None


def cache_dir() -> Path:
    """ikmo's cache folder (created on demand)."""
    path = Path(os.environ.get("IKMO_CACHE", Path.home() / ".cache" / "ikmo"))
    path.mkdir(parents=True, exist_ok=True)
    return path


def assets_dir() -> Path:
    """Files shipped inside the package (default checkpoint, small fixtures)."""
    return _PACKAGE_DIR / "assets"
