"""The HumanML3D folder layout, shared by the dataset reader and the converter.

::

    ROOT/new_joint_vecs/<id>.npy   features [T, 263] (KIT: 251), float32
    ROOT/new_joints/<id>.npy       joints recovered from them [T, 22, 3] (optional)
    ROOT/texts/<id>.txt            caption#tokens#start#end lines
    ROOT/Mean.npy, ROOT/Std.npy    normalisation [D]
    ROOT/train.txt val.txt test.txt (train_val.txt, all.txt)   one id per line
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from ikmo.errors import DataError
from ikmo.utils.atomic import write_text_atomic

MOTION_DIR = "new_joint_vecs"
JOINTS_DIR = "new_joints"
TEXT_DIR = "texts"
GENERATED_TEXT_DIR = "texts_generated"  # captions written from the motion (`ikmo data captions`)
MEAN_FILE = "Mean.npy"
STD_FILE = "Std.npy"
SPLITS = ("train", "val", "test")
EXTRA_SPLITS = ("train_val", "all")
REPORT_FILE = "convert_report.json"

_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+-]*$")


def check_folder(root: str | os.PathLike[str], split: str | None = None) -> Path:
    """``root`` if it is a dataset folder, else a :class:`DataError` listing what is missing."""
    path = Path(root)
    if not path.is_dir():
        raise DataError(f"{path}: dataset folder not found")
    wanted = [MOTION_DIR + "/", TEXT_DIR + "/", MEAN_FILE, STD_FILE]
    if split is not None:
        wanted.append(f"{split}.txt")
    missing = [w for w in wanted if not (path / w.rstrip("/")).exists()]
    if missing:
        have = sorted(p.name + ("/" if p.is_dir() else "") for p in path.iterdir())[:12]
        raise DataError(
            f"{path}: not a HumanML3D-style dataset folder: missing {', '.join(missing)} "
            f"(it holds: {', '.join(have) if have else 'nothing'})"
        )
    return path


def read_split(path: str | os.PathLike[str]) -> list[str]:
    """Ids of a split file, in order (blank lines ignored; duplicates rejected)."""
    p = Path(path)
    try:
        lines = p.read_text(encoding="utf-8").splitlines()
    except OSError as e:
        raise DataError(f"{p}: cannot read the split file ({e.strerror or e})") from None
    ids: list[str] = []
    seen: set[str] = set()
    for i, line in enumerate(lines, 1):
        name = line.strip()
        if not name:
            continue
        if "/" in name or "\\" in name or name.startswith("."):
            raise DataError(f"{p}:{i}: {name!r} is not a motion id")
        if name in seen:
            raise DataError(f"{p}:{i}: id {name!r} is listed twice")
        seen.add(name)
        ids.append(name)
    return ids


def write_split(path: str | os.PathLike[str], ids: list[str]) -> None:
    write_text_atomic(path, "".join(f"{i}\n" for i in ids))


def safe_id(text: str) -> str:
    """A file-name-safe clip id from a path-like string."""
    out = re.sub(r"[^A-Za-z0-9._+-]+", "_", text).strip("._-")
    if not out:
        raise DataError(f"cannot make a clip id from {text!r}")
    if not _ID.match(out):
        out = "x" + out
    return out
