"""Acclaim ASF (skeleton) / AMC (motion) reader, as used by the CMU motion-capture database.

The PyPI readers for this format are unmaintained one-offs, so it is written here and fuzzed
like the BVH reader. The result is a :class:`~ikmo.data.mocap.MocapClip` in which joint
``<bone>`` sits where that bone *starts* (its parent's end), as in BVH; ``<bone>_end`` marks
the end of a bone without children. CMU conventions: ``dof`` and ``axis`` angles compose in
the listed order (first listed applied first), a bone's global rotation is
``parent · C · M · C⁻¹`` with ``C`` from its ``axis``; ``:units length 0.45`` means a value
``v`` is ``v / 0.45`` inches.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ikmo.data import _quat
from ikmo.data.mocap import MocapClip
from ikmo.errors import DataError

CMU_FPS = 120.0
_ROT_DOF = {"rx": "x", "ry": "y", "rz": "z"}
_POS_DOF = {"tx": 0, "ty": 1, "tz": 2}


@dataclass
class Bone:
    name: str
    direction: np.ndarray
    length: float
    axis: np.ndarray  # degrees
    axis_order: str
    dof: tuple[str, ...]
    line: int


@dataclass
class AsfSkeleton:
    """A parsed ``.asf``: bones, their tree and the units."""

    source: Path
    bones: dict[str, Bone]
    children: dict[str, list[str]]
    parent: dict[str, str]
    root_order: tuple[str, ...]
    root_axis: str
    root_orientation: np.ndarray
    length_unit: float = 1.0  # ``:units length``
    angle_unit: str = "deg"
    dof_bones: list[str] = field(default_factory=list)

    @property
    def metres_per_unit(self) -> float:
        return 0.0254 / self.length_unit


def _floats(words: list[str], n: int, source: Path, line: int, what: str) -> np.ndarray:
    if len(words) < n:
        raise DataError(f"{source}:{line}: {what} needs {n} numbers, got {len(words)}")
    try:
        values = np.array([float(w) for w in words[:n]])
    except ValueError:
        raise DataError(f"{source}:{line}: {what} must be numbers, got '{' '.join(words[:n])[:60]}'") from None
    if not np.all(np.isfinite(values)):
        raise DataError(f"{source}:{line}: {what} is not finite")
    return values


def parse_asf(text: str, source: str | os.PathLike[str] = "<string>") -> AsfSkeleton:
    """Parse ASF text."""
    src = Path(source)
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    section = ""
    bones: dict[str, Bone] = {}
    children: dict[str, list[str]] = {}
    parent: dict[str, str] = {}
    parent_line: dict[str, int] = {}
    root_order: tuple[str, ...] = ("tx", "ty", "tz", "rx", "ry", "rz")
    root_axis = "XYZ"
    root_orientation = np.zeros(3)
    length_unit = 1.0
    angle_unit = "deg"
    current: dict[str, object] | None = None
    seen_sections: set[str] = set()
    in_hierarchy_block = False
    for i, raw in enumerate(lines, 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith(":"):
            if current is not None:
                raise DataError(f"{src}:{i}: bone {current.get('name', '?')!r} lacks its 'end'")
            words = line.split()
            section = words[0][1:].lower()
            seen_sections.add(section)
            if section == "units" and len(words) > 1:
                raise DataError(f"{src}:{i}: ':units' takes its values on the following lines")
            continue
        words = line.split()
        key = words[0].lower()
        if section == "units":
            if key == "length":
                length_unit = float(_floats(words[1:], 1, src, i, "units length")[0])
                if length_unit <= 0:
                    raise DataError(f"{src}:{i}: units length must be positive")
            elif key == "angle":
                if len(words) < 2 or words[1].lower() not in ("deg", "rad"):
                    raise DataError(f"{src}:{i}: units angle must be 'deg' or 'rad'")
                angle_unit = words[1].lower()
        elif section == "root":
            if key == "order":
                root_order = tuple(w.lower() for w in words[1:])
                bad = [w for w in root_order if w not in _ROT_DOF and w not in _POS_DOF]
                if bad or len(set(root_order)) != len(root_order):
                    raise DataError(f"{src}:{i}: root order must list TX TY TZ RX RY RZ once each, got {' '.join(words[1:])}")
            elif key == "axis":
                root_axis = words[1].upper() if len(words) > 1 else ""
                if sorted(root_axis) != ["X", "Y", "Z"]:
                    raise DataError(f"{src}:{i}: root axis must be a permutation of XYZ, got '{root_axis}'")
            elif key == "orientation":
                root_orientation = _floats(words[1:], 3, src, i, "root orientation")
        elif section == "bonedata":
            if key == "begin":
                if current is not None:
                    raise DataError(f"{src}:{i}: 'begin' inside bone {current.get('name', '?')!r}")
                current = {"line": i}
            elif key == "end":
                if current is None:
                    raise DataError(f"{src}:{i}: 'end' without 'begin'")
                bone = _make_bone(current, src, i)
                if bone.name in bones or bone.name == "root":
                    raise DataError(f"{src}:{i}: bone name {bone.name!r} is used twice")
                bones[bone.name] = bone
                current = None
            elif current is None:
                raise DataError(f"{src}:{i}: '{words[0][:40]}' outside a begin/end bone block")
            elif key == "name":
                current["name"] = words[1] if len(words) > 1 else ""
            elif key == "direction":
                current["direction"] = _floats(words[1:], 3, src, i, "direction")
            elif key == "length":
                current["length"] = float(_floats(words[1:], 1, src, i, "length")[0])
            elif key == "axis":
                current["axis"] = _floats(words[1:], 3, src, i, "axis")
                order = words[4].upper() if len(words) > 4 else "XYZ"
                if sorted(order) != ["X", "Y", "Z"]:
                    raise DataError(f"{src}:{i}: axis order must be a permutation of XYZ, got '{order}'")
                current["axis_order"] = order
            elif key == "dof":
                dof = tuple(w.lower() for w in words[1:])
                bad = [w for w in dof if w not in _ROT_DOF]
                if bad:
                    raise DataError(f"{src}:{i}: unsupported dof {bad[0]!r} (bones may rotate: rx ry rz)")
                if len(set(dof)) != len(dof):
                    raise DataError(f"{src}:{i}: dof lists a channel twice")
                current["dof"] = dof
        elif section == "hierarchy":
            if key == "begin":
                in_hierarchy_block = True
                continue
            if key == "end":
                in_hierarchy_block = False
                continue
            if not in_hierarchy_block:
                raise DataError(f"{src}:{i}: hierarchy lines must sit between 'begin' and 'end'")
            for child in words[1:]:
                if child not in bones:
                    raise DataError(f"{src}:{i}: hierarchy names bone {child!r}, which ':bonedata' does not define")
                if child in parent:
                    raise DataError(f"{src}:{i}: bone {child!r} has two parents")
                if words[0] != "root" and words[0] not in bones:
                    raise DataError(f"{src}:{i}: hierarchy names bone {words[0]!r}, which ':bonedata' does not define")
                parent[child] = words[0]
                parent_line[child] = i
                children.setdefault(words[0], []).append(child)
    if current is not None:
        raise DataError(f"{src}:{len(lines)}: file ends inside bone {current.get('name', '?')!r} (truncated?)")
    for need in ("root", "bonedata", "hierarchy"):
        if need not in seen_sections:
            raise DataError(f"{src}:{len(lines)}: not an ASF skeleton: no ':{need}' section")
    for name in bones:
        if name not in parent:
            raise DataError(f"{src}:{bones[name].line}: bone {name!r} is not attached in ':hierarchy'")
    _check_acyclic(parent, parent_line, src)
    skel = AsfSkeleton(
        source=src,
        bones=bones,
        children=children,
        parent=parent,
        root_order=root_order,
        root_axis=root_axis,
        root_orientation=root_orientation,
        length_unit=length_unit,
        angle_unit=angle_unit,
    )
    skel.dof_bones = [b for b in bones if bones[b].dof]
    return skel


def _check_acyclic(parent: dict[str, str], line: dict[str, int], src: Path) -> None:
    for start in parent:
        seen = {start}
        node = start
        while node in parent:
            node = parent[node]
            if node in seen:
                raise DataError(f"{src}:{line[node]}: ':hierarchy' has a cycle through bone {node!r}")
            seen.add(node)
        if node != "root":
            raise DataError(f"{src}:{line[start]}: bone {start!r} does not lead back to 'root' in ':hierarchy'")


def _make_bone(fields: dict[str, object], src: Path, line: int) -> Bone:
    name = fields.get("name")
    if not name:
        raise DataError(f"{src}:{line}: bone without a 'name'")
    for need in ("direction", "length"):
        if need not in fields:
            raise DataError(f"{src}:{line}: bone {name!r} has no '{need}'")
    direction = np.asarray(fields["direction"], dtype=np.float64)
    norm = float(np.linalg.norm(direction))
    length = float(fields["length"])  # type: ignore[arg-type]
    if length < 0:
        raise DataError(f"{src}:{line}: bone {name!r} has a negative length")
    if norm < 1e-9 and length > 0:
        raise DataError(f"{src}:{line}: bone {name!r} has a zero direction")
    return Bone(
        name=str(name),
        direction=direction / norm if norm > 0 else direction,
        length=length,
        axis=np.asarray(fields.get("axis", np.zeros(3)), dtype=np.float64),
        axis_order=str(fields.get("axis_order", "XYZ")),
        dof=tuple(fields.get("dof", ())),  # type: ignore[arg-type]
        line=int(fields["line"]),  # type: ignore[arg-type]
    )


def read_asf(path: str | os.PathLike[str]) -> AsfSkeleton:
    p = Path(path)
    try:
        text = p.read_bytes().decode("utf-8", errors="replace")
    except OSError as e:
        raise DataError(f"{p}: cannot read the file ({e.strerror or e})") from None
    return parse_asf(text, p)


def find_asf(amc: Path) -> Path:
    """The skeleton of ``amc``: ``<subject>.asf`` beside it (CMU: ``01_02.amc`` → ``01.asf``), or
    the only ``.asf`` in its folder."""
    folder = amc.parent
    subject = amc.stem.split("_")[0]
    looked = [folder / f"{subject}.asf", folder / f"{amc.stem}.asf"]
    for cand in looked:
        if cand.is_file():
            return cand
    found = sorted(folder.glob("*.asf")) + sorted(folder.glob("*.ASF"))
    if len(found) == 1:
        return found[0]
    if found:
        raise DataError(
            f"{amc}: AMC motion needs its ASF skeleton; {len(found)} .asf files sit beside it and none is "
            f"named {looked[0].name} (pass the skeleton explicitly: --asf FILE)"
        )
    raise DataError(
        f"{amc}: AMC motion without its ASF skeleton (looked for {looked[0].name} and any *.asf in {folder}; "
        "pass one with --asf FILE)"
    )


def parse_amc(text: str, skeleton: AsfSkeleton, source: str | os.PathLike[str] = "<string>") -> MocapClip:
    """Parse AMC text against ``skeleton`` (CMU's 120 fps: AMC files do not store a rate)."""
    src = Path(source)
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    root_n = len(skeleton.root_order)
    want = {b: len(skeleton.bones[b].dof) for b in skeleton.dof_bones}
    want["root"] = root_n
    values: dict[str, list[list[str]]] = {b: [] for b in want}
    frame_lines: list[int] = []
    seen: set[str] = set()
    degrees = skeleton.angle_unit == "deg"

    def close_frame(at: int) -> None:
        if frame_lines and len(seen) != len(want):
            missing = sorted(set(want) - seen)
            raise DataError(f"{src}:{at}: frame {len(frame_lines)} (from line {frame_lines[-1]}) lacks bone {missing[0]!r}")

    for i, raw in enumerate(lines, 1):
        line = raw.strip()
        if not line or line[0] in "#:":
            if line.upper().startswith(":RADIANS"):
                degrees = False
            continue
        words = line.split()
        if len(words) == 1 and words[0].isdigit():
            close_frame(i)
            if int(words[0]) != len(frame_lines) + 1 and not (not frame_lines and int(words[0]) in (0, 1)):
                raise DataError(f"{src}:{i}: frame number {words[0]} does not follow frame {len(frame_lines)}")
            frame_lines.append(i)
            seen = set()
            continue
        if not frame_lines:
            raise DataError(f"{src}:{i}: bone values before the first frame number ('{line[:40]}')")
        name = words[0]
        if name not in want:
            if name in skeleton.bones:
                raise DataError(f"{src}:{i}: bone {name!r} has no dof in the ASF but carries values here")
            raise DataError(f"{src}:{i}: unknown bone {name!r} (not in {skeleton.source.name})")
        if name in seen:
            raise DataError(f"{src}:{i}: bone {name!r} appears twice in frame {len(frame_lines)}")
        if len(words) - 1 != want[name]:
            raise DataError(f"{src}:{i}: bone {name!r} has {len(words) - 1} values, the ASF declares {want[name]}")
        seen.add(name)
        values[name].append(words[1:])
    if not frame_lines:
        raise DataError(f"{src}:{len(lines)}: no frames (not an AMC motion?)")
    close_frame(len(lines))
    arrays: dict[str, np.ndarray] = {}
    for name, rows in values.items():
        try:
            arr = np.array(rows, dtype=np.float64).reshape(len(frame_lines), want[name])
        except ValueError:
            for k, row in enumerate(rows):
                try:
                    np.array(row, dtype=np.float64)
                except ValueError:
                    raise DataError(
                        f"{src}:{frame_lines[k]}: frame {k + 1}, bone {name!r} holds '{' '.join(row)[:40]}', not numbers"
                    ) from None
            raise
        bad = ~np.isfinite(arr)
        if bad.any():
            k = int(np.argwhere(bad.any(axis=1))[0, 0])
            raise DataError(f"{src}:{frame_lines[k]}: frame {k + 1}, bone {name!r} holds a non-finite value (NaN or inf)")
        arrays[name] = arr if degrees else np.degrees(arr)
    if not degrees:
        # Translations are lengths, not angles: undo the conversion for the root's tx/ty/tz.
        root = arrays["root"]
        for c, w in enumerate(skeleton.root_order):
            if w in _POS_DOF:
                root[:, c] = np.radians(root[:, c])
    return _build_clip(skeleton, arrays, src)


def _axis_quat(angles: np.ndarray, order: str) -> np.ndarray:
    """``C`` of a bone: its ``axis`` angles composed in the listed order (first applied first)."""
    idx = ["XYZ".index(c) for c in order]
    return _quat.from_euler(order, angles[idx][None], intrinsic=False)[0]


def _build_clip(skel: AsfSkeleton, arrays: dict[str, np.ndarray], src: Path) -> MocapClip:
    t = arrays["root"].shape[0]
    order: list[str] = ["root"]
    k = 0
    while k < len(order):
        order.extend(skel.children.get(order[k], []))
        k += 1
    names: list[str] = []
    parents: list[int] = []
    offsets: list[np.ndarray] = []
    rotations: list[np.ndarray] = []
    is_end: list[bool] = []
    index: dict[str, int] = {}

    def add(name: str, parent: int, offset: np.ndarray, rot: np.ndarray | None, end: bool = False) -> None:
        index[name] = len(names)
        names.append(name)
        parents.append(parent)
        offsets.append(offset)
        rotations.append(rot if rot is not None else _quat.identity((t,)))
        is_end.append(end)

    # Root: translation and rotation from the AMC columns, in the ASF's ':root order'.
    root_vals = arrays["root"]
    trans = np.zeros((t, 3))
    rot_cols = [(c, w) for c, w in enumerate(skel.root_order) if w in _ROT_DOF]
    for c, w in enumerate(skel.root_order):
        if w in _POS_DOF:
            trans[:, _POS_DOF[w]] = root_vals[:, c]
    c_root = _axis_quat(skel.root_orientation, skel.root_axis)
    if rot_cols:
        seq = "".join(_ROT_DOF[w] for _, w in rot_cols)
        m_root = _quat.from_euler(seq, root_vals[:, [c for c, _ in rot_cols]], intrinsic=False)
    else:
        m_root = _quat.identity((t,))
    add("root", -1, np.zeros(3), _quat.mul(c_root[None], m_root))

    for name in order[1:]:
        bone = skel.bones[name]
        par = skel.parent[name]
        offset = np.zeros(3) if par == "root" else skel.bones[par].direction * skel.bones[par].length
        c = _axis_quat(bone.axis, bone.axis_order)
        c_inv = c * np.array([1.0, -1.0, -1.0, -1.0])
        if bone.dof:
            m = _quat.from_euler("".join(_ROT_DOF[d] for d in bone.dof), arrays[name], intrinsic=False)
            local = _quat.mul(_quat.mul(c[None], m), c_inv[None])
        else:
            local = None
        add(name, index[par], offset, local)
    for name in order[1:]:
        if not skel.children.get(name):
            bone = skel.bones[name]
            add(f"{name}_end", index[name], bone.direction * bone.length, None, end=True)
    # Children were appended breadth-first and end sites last, so parents precede children.
    return MocapClip(
        source=src,
        names=tuple(names),
        parents=tuple(parents),
        offsets=np.array(offsets),
        rotations=np.stack(rotations, axis=1),
        translations={0: trans},
        fps=CMU_FPS,
        fps_header=CMU_FPS,
        is_end=tuple(is_end),
        metres_per_unit=skel.metres_per_unit,
        format="asf/amc",
        notes=("AMC stores no frame rate; CMU's 120 fps assumed",),
    )


def read_amc(path: str | os.PathLike[str], asf: str | os.PathLike[str] | AsfSkeleton | None = None) -> MocapClip:
    """Read an ``.amc`` motion with its skeleton (found beside it when not given)."""
    p = Path(path)
    if asf is None:
        skel = read_asf(find_asf(p))
    elif isinstance(asf, AsfSkeleton):
        skel = asf
    else:
        skel = read_asf(asf)
    try:
        text = p.read_bytes().decode("utf-8", errors="replace")
    except OSError as e:
        raise DataError(f"{p}: cannot read the file ({e.strerror or e})") from None
    return parse_amc(text, skel, p)
