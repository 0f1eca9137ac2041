"""Build the installable Blender add-on zip from ``blender/ikmo_blender`` in the checkout.

The zip also gets a copy of :mod:`ikmo.export.rig` (pure numpy; Blender's Python has numpy but
not ikmo), ``skeletons.json`` written from :mod:`ikmo.skeleton` and ``joint_maps.json`` from
:mod:`ikmo.data.joint_maps`, so the rig fitter and the tables keep one source each.

    python -m ikmo.export.blender_addon build -o dist/ikmo_blender.zip
"""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import typer

from ikmo.errors import MissingResourceError
from ikmo.paths import source_root
from ikmo.skeleton import get_skeleton
from ikmo.utils.atomic import write_bytes_atomic

ADDON_NAME = "ikmo_blender"
SKELETONS = ("humanml3d", "kit")
_RIG_SOURCE = Path(__file__).with_name("rig.py")
_GENERATED = ("rig.py", "skeletons.json", "joint_maps.json")


def addon_source_dir(source: str | Path | None = None) -> Path:
    """``blender/ikmo_blender`` of the checkout (or ``source``), checked to be the add-on."""
    candidates = [Path(source)] if source is not None else []
    if source is None and (root := source_root()) is not None:
        candidates.append(root / "blender" / ADDON_NAME)
    for c in candidates:
        if (c / "__init__.py").is_file() and (c / "importer.py").is_file():
            return c
    looked = ", ".join(str(c) for c in candidates) or "nowhere (ikmo is not running from a source checkout)"
    raise MissingResourceError(f"the Blender add-on sources were not found (looked in {looked}); pass --source blender/{ADDON_NAME}")


def skeleton_tables() -> dict[str, dict]:
    """The tables the add-on needs, from ikmo's single source (the Rust skeleton tables)."""
    out = {}
    for name in SKELETONS:
        s = get_skeleton(name)
        out[name] = {
            "name": s.name,
            "joint_names": list(s.joint_names),
            "parents": list(s.parents),
            "raw_offsets": s.raw_offsets.astype(float).tolist(),
            "chains": [list(c) for c in s.chains],
            "units_per_metre": s.units_per_metre,
            "fps": s.fps,
            "max_frames": s.max_frames,
        }
    return out


# Rigs whose keyed poses the Generate panel reads as keyframes (besides ikmo's own bone names).
ADDON_JOINT_MAPS = ("smpl-22", "blender-19")


def joint_map_tables() -> dict[str, dict]:
    """Bone names → HumanML3D joints for the rigs in :data:`ADDON_JOINT_MAPS` (one source:
    :mod:`ikmo.data.joint_maps`)."""
    from ikmo.data.joint_maps import builtin_map

    return {name: builtin_map(name).model_dump(mode="json")["joints"] for name in ADDON_JOINT_MAPS}


def addon_zip_bytes(source: str | Path | None = None) -> bytes:
    """The add-on zip: ``ikmo_blender/`` with its modules, the rig fitter and the skeleton tables."""
    src = addon_source_dir(source)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for path in sorted(src.rglob("*")):
            rel = path.relative_to(src)
            if path.is_dir() or "__pycache__" in rel.parts or path.suffix in {".pyc", ".pyo"} or rel.as_posix() in _GENERATED:
                continue
            z.write(path, f"{ADDON_NAME}/{rel.as_posix()}")
        z.writestr(f"{ADDON_NAME}/rig.py", _RIG_SOURCE.read_text(encoding="utf-8"))
        z.writestr(f"{ADDON_NAME}/skeletons.json", json.dumps(skeleton_tables(), indent=1))
        z.writestr(f"{ADDON_NAME}/joint_maps.json", json.dumps(joint_map_tables(), indent=1))
    return buf.getvalue()


def build_addon(output: str | Path, source: str | Path | None = None) -> Path:
    """Write the add-on zip to ``output`` (atomically) and return its path."""
    output = Path(output)
    write_bytes_atomic(output, addon_zip_bytes(source))
    return output


app = typer.Typer(add_completion=False, no_args_is_help=True, help="Build the ikmo Blender add-on.")


@app.command()
def build(
    output: Path = typer.Option(Path("dist/ikmo_blender.zip"), "-o", "--output", help="Where to write the zip."),
    source: Path | None = typer.Option(None, "--source", help=f"The add-on folder (default: blender/{ADDON_NAME} of the checkout)."),
) -> None:
    """Build the installable zip (Blender: Edit > Preferences > Add-ons > Install from Disk)."""
    path = build_addon(output, source)
    typer.echo(f"wrote {path} ({path.stat().st_size} bytes)")


@app.callback()
def _main() -> None:
    """Build the ikmo Blender add-on."""


if __name__ == "__main__":
    app()
