"""Motion-capture files → a HumanML3D-style folder that :class:`~ikmo.data.MotionDataset` reads.

Per source file: read (BVH, ASF/AMC, or ``.npy`` joints ``[T, 22, 3]`` in HumanML3D order),
retarget to the 22 joints in metres, Y up, 20 fps (:mod:`ikmo.data.retarget`), cut long takes
into windows of at most 196 feature frames with overlap, optionally add the mirrored copy,
encode each window with :func:`ikmo.kinematics.features_from_joints` (HumanML3D ``process_file``),
decode it again and audit it against the independently normalised source joints
(:mod:`ikmo.data.checks`), and write the clip's files atomically. A marker per finished
source lets a re-run skip it. After all files: ``Mean.npy``/``Std.npy`` (HumanML3D's grouped
std), split files by take, and ``convert_report.json``.
"""

from __future__ import annotations

import fnmatch
import hashlib
import json
import os
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ikmo.data import layout
from ikmo.data.captions import TEMPLATE
from ikmo.data.joint_maps import JointMap
from ikmo.data.retarget import MIRROR, Handedness, Retargeted, RetargetOptions, retarget_clip, retarget_joints
from ikmo.data.sources import SourceInfo, discover, sidecar_captions
from ikmo.data.splits import DEFAULT_FRACTIONS, assign_splits
from ikmo.errors import DataError, IkmoError
from ikmo.utils.atomic import atomic_path, write_text_atomic

MOTION_SUFFIXES = (".bvh", ".amc", ".npy")
_MARKERS = ".ikmo-convert"
_FORMAT_VERSION = 1


@dataclass(frozen=True)
class ConvertConfig:
    """Everything that shapes the output (it is hashed into each file's done-marker)."""

    fps: float = 20.0
    max_frames: int = 196  # feature frames per clip (HumanML3D's cap)
    min_frames: int = 40  # takes shorter than this (feature frames) are skipped
    overlap: int = 48  # feature frames shared by consecutive clips of a long take
    mirror: bool = False  # also write HumanML3D's "M" copies
    units: str | float | None = None  # metres per unit or a unit name, for every file
    up: str | None = None  # up axis for every file
    handedness: Handedness = "check"
    fps_override: tuple[tuple[str, float], ...] = ()  # (glob on the path, true fps); "*" for all
    joints_fps: float = 20.0  # frame rate of .npy joint inputs
    asf: str | None = None  # skeleton for .amc files that have none beside them
    caption: str = TEMPLATE  # used when a source has no description
    id_prefix: str = ""
    split_fractions: tuple[tuple[str, float], ...] = tuple(DEFAULT_FRACTIONS.items())
    tolerance_m: float = 0.02  # audit: decoded features vs normalised source joints
    stats_over: Literal["all", "train"] = "all"  # HumanML3D: all files, mirrored ones included
    write_joints: bool = True  # new_joints/ (decoded joints, as HumanML3D ships)

    def __post_init__(self) -> None:
        if not self.fps > 0:
            raise DataError(f"fps must be positive, got {self.fps}")
        if not 1 <= self.min_frames <= self.max_frames:
            raise DataError(f"need 1 <= min_frames <= max_frames, got {self.min_frames} and {self.max_frames}")
        if not 0 <= self.overlap < self.max_frames:
            raise DataError(f"overlap must be in [0, max_frames), got {self.overlap}")
        if self.handedness not in ("check", "fix", "ignore"):
            raise DataError(f"handedness must be check, fix or ignore, got {self.handedness!r}")
        for pattern, fps in self.fps_override:
            if not (isinstance(fps, int | float) and fps > 0):
                raise DataError(f"fps override for {pattern!r} must be positive, got {fps}")

    def fps_for(self, path: Path) -> float | None:
        for pattern, fps in self.fps_override:
            if pattern in ("*", "") or fnmatch.fnmatch(path.as_posix(), pattern) or fnmatch.fnmatch(path.name, pattern):
                return float(fps)
        return None


@dataclass
class ClipRecord:
    id: str
    take: str
    group: str
    frames: int  # feature frames
    start: int  # first joint frame of the window in the take (20 fps)
    mirrored: bool
    captions: list[str]
    audit: dict[str, float]
    split: str = ""


@dataclass
class FileRecord:
    source: str
    status: Literal["converted", "cached", "skipped"]
    reason: str = ""
    clips: list[ClipRecord] = field(default_factory=list)
    take: str = ""
    frames_20fps: int = 0
    fps_header: float | None = None
    fps_used: float | None = None
    joint_map: str = ""
    units: str = ""
    metres_per_unit: float | None = None
    up: str = ""
    notes: list[str] = field(default_factory=list)
    seconds: float = 0.0

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FileRecord:
        d = dict(d)
        d["clips"] = [ClipRecord(**c) for c in d.get("clips", [])]
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})


@dataclass
class ConvertReport:
    out_dir: Path
    files: list[FileRecord]
    splits: dict[str, int]
    warnings: list[str]
    seconds: float
    settings: dict[str, Any]

    @property
    def clips(self) -> list[ClipRecord]:
        return [c for f in self.files for c in f.clips]

    @property
    def skipped(self) -> list[FileRecord]:
        return [f for f in self.files if f.status == "skipped"]

    def to_dict(self) -> dict[str, Any]:
        clips = self.clips
        return {
            "format_version": _FORMAT_VERSION,
            "out_dir": str(self.out_dir),
            "clips": len(clips),
            "frames": int(sum(c.frames for c in clips)),
            "mirrored_clips": sum(c.mirrored for c in clips),
            "files_converted": sum(f.status == "converted" for f in self.files),
            "files_cached": sum(f.status == "cached" for f in self.files),
            "files_skipped": len(self.skipped),
            "skipped": [{"source": f.source, "reason": f.reason} for f in self.skipped],
            "splits": self.splits,
            "max_audit_error_m": max((c.audit.get("max_joint_error_m", 0.0) for c in clips), default=0.0),
            "warnings": self.warnings,
            "seconds": round(self.seconds, 3),
            "settings": self.settings,
            "files": [asdict(f) for f in self.files],
        }


# --- inputs ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Source:
    path: Path
    id_stem: str
    info: SourceInfo | None


def collect_sources(paths: Iterable[str | os.PathLike[str]]) -> tuple[list[Path], list[FileRecord], dict[Path, Path]]:
    """Motion files under ``paths`` (sorted), reported skips for files that are not motions, and
    each file's base folder (for ids)."""
    found: list[Path] = []
    skipped: list[FileRecord] = []
    base: dict[Path, Path] = {}
    for arg in paths:
        p = Path(arg)
        if not p.exists():
            raise DataError(f"{p}: no such file or folder")
        if p.is_dir():
            files = sorted(
                f
                for f in p.rglob("*")
                if f.is_file() and f.suffix.lower() in MOTION_SUFFIXES and not any(part.startswith(".") for part in f.relative_to(p).parts)
            )
            if not files:
                raise DataError(f"{p}: no motion files (.bvh, .amc, .npy) found in this folder")
            for f in files:
                base.setdefault(f, p)
            found.extend(files)
        elif p.suffix.lower() in MOTION_SUFFIXES:
            found.append(p)
            base.setdefault(p, p.parent)
        elif p.suffix.lower() == ".asf":
            skipped.append(FileRecord(str(p), "skipped", "an ASF file is a skeleton without motion: convert its .amc files"))
        else:
            skipped.append(FileRecord(str(p), "skipped", f"unsupported format {p.suffix or '(no suffix)'} (.bvh, .amc, .npy)"))
    unique = list(dict.fromkeys(found))
    if not unique and not skipped:
        raise DataError("no input files given")
    return unique, skipped, base


def _plan(files: list[Path], base: dict[Path, Path], info: Callable[[Path], SourceInfo | None]) -> list[_Source]:
    out: list[_Source] = []
    used: dict[str, Path] = {}
    for f in files:
        meta = info(f)
        if meta is not None and meta.id_stem:
            stem = meta.id_stem
        else:
            rel = f.relative_to(base[f]) if f.is_relative_to(base[f]) else Path(f.name)
            stem = rel.with_suffix("").as_posix()
        stem = layout.safe_id(stem)
        if stem in used and used[stem] != f:
            stem = f"{stem}-{hashlib.sha1(str(f.resolve()).encode()).hexdigest()[:6]}"
        used[stem] = f
        out.append(_Source(f, stem, meta))
    return out


# --- one file ----------------------------------------------------------------------------------


def windows(n_frames: int, max_frames: int, min_frames: int, overlap: int) -> list[tuple[int, int]]:
    """Joint-frame windows ``[start, end)``: each gives ``end - start - 1`` feature frames
    (at most ``max_frames``); the last window ends with the take."""
    clip_len = max_frames + 1
    if n_frames < min_frames + 1:
        return []
    if n_frames <= clip_len:
        return [(0, n_frames)]
    hop = clip_len - overlap
    starts = list(range(0, n_frames - clip_len + 1, hop))
    if starts[-1] + clip_len < n_frames:
        starts.append(n_frames - clip_len)
    return [(s, s + clip_len) for s in starts]


def _load(src: _Source, cfg: ConvertConfig, joint_map: JointMap | None) -> Retargeted:
    opts = RetargetOptions(fps=cfg.fps, units=cfg.units, up=cfg.up, handedness=cfg.handedness)
    suffix = src.path.suffix.lower()
    override = cfg.fps_for(src.path)
    if suffix == ".npy":
        try:
            arr = np.load(src.path, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise DataError(f"{src.path}: not a readable .npy array ({e})") from None
        return retarget_joints(arr, src.path, override or cfg.joints_fps, opts, metres_per_unit=None if cfg.units else 1.0)
    if suffix == ".amc":
        from ikmo.data.asfamc import read_amc

        asf = src.info.asf if src.info and src.info.asf else (Path(cfg.asf) if cfg.asf else None)
        clip = read_amc(src.path, asf=asf)
    else:
        from ikmo.data.bvh import read_bvh

        clip = read_bvh(src.path)
    if override is not None:
        clip = clip.with_fps(override, f"frame rate {override:g} given for this file (header says {clip.fps_header:.4g})")
    elif src.info is not None and src.info.fps is not None:
        clip = clip.with_fps(src.info.fps, f"frame rate {src.info.fps:g} from the corpus metadata: {src.info.fps_note}")
    return retarget_clip(clip, joint_map, opts)


def load_joints(
    path: str | os.PathLike[str], *, config: ConvertConfig | None = None, mapping: JointMap | None = None
) -> Retargeted:
    """One motion file → its 22 retargeted joints (metres, Y up, 20 fps), as the converter sees it."""
    p = Path(path)
    return _load(_Source(p, p.stem, discover([p])(p)), config or ConvertConfig(), mapping)


def _captions(src: _Source, cfg: ConvertConfig) -> list[str]:
    if src.info is not None and src.info.captions:
        return list(src.info.captions)
    side = sidecar_captions(src.path)
    return list(side) if side else [cfg.caption]


def _write_clip(out: Path, clip_id: str, feats: np.ndarray, decoded: np.ndarray | None, captions: list[str]) -> None:
    from ikmo.data.texts import format_line, make_caption

    with atomic_path(out / layout.MOTION_DIR / f"{clip_id}.npy") as tmp:
        np.save(tmp, feats.astype(np.float32))
    if decoded is not None:
        with atomic_path(out / layout.JOINTS_DIR / f"{clip_id}.npy") as tmp:
            np.save(tmp, decoded.astype(np.float32))
    write_text_atomic(out / layout.TEXT_DIR / f"{clip_id}.txt", "".join(format_line(make_caption(c)) + "\n" for c in captions))


def _encode(batch: list[np.ndarray]) -> list[np.ndarray | IkmoError]:
    """Features of each joint window; windows of one length go to the Rust core together."""
    from ikmo import kinematics

    out: list[np.ndarray | IkmoError] = [None] * len(batch)  # type: ignore[list-item]
    by_len: dict[int, list[int]] = {}
    for i, j in enumerate(batch):
        by_len.setdefault(len(j), []).append(i)
    for idx in by_len.values():
        try:
            feats = kinematics.features_from_joints(np.stack([batch[i] for i in idx]))
            for k, i in enumerate(idx):
                out[i] = feats[k]
        except IkmoError:
            for i in idx:
                try:
                    out[i] = kinematics.features_from_joints(batch[i])
                except IkmoError as e:
                    out[i] = e
    return out


def caption_fallback_warnings(records: list[FileRecord]) -> list[str]:
    """One warning per kind of caption fallback (an unknown label, a missing label file), with
    how many files it hit and the first of them; each file's note names its own."""
    kinds: dict[str, list[str]] = {}
    for r in records:
        for note in r.notes:
            if note.startswith("caption fallback: "):
                kind = note.removeprefix("caption fallback: ").split(": caption made", 1)[0]
                kinds.setdefault(kind, []).append(Path(r.source).name)
    return [f"{kind}: {len(files)} file(s) captioned from their file name and label text (first: {files[0]})"
            for kind, files in kinds.items()]


def convert_one(src: _Source, cfg: ConvertConfig, joint_map: JointMap | None, out: Path) -> FileRecord:
    """Convert one source file into ``out`` (clip files only; splits and stats come later)."""
    from ikmo import kinematics
    from ikmo.data.checks import audit_clip
    from ikmo.data.texts import swap_left_right
    from ikmo.skeleton import HUMANML3D

    t0 = time.perf_counter()
    rec = FileRecord(source=str(src.path), status="skipped")
    info = src.info or SourceInfo()
    rec.take = info.take or f"file:{src.id_stem}"
    try:
        r = _load(src, cfg, joint_map)
    except (IkmoError, OSError) as e:
        rec.reason = str(e)
        rec.seconds = time.perf_counter() - t0
        return rec
    rec.frames_20fps, rec.fps_header, rec.fps_used = r.frames, r.header_fps, r.source_fps
    rec.joint_map, rec.units, rec.metres_per_unit, rec.up = r.map_name, r.units_from, r.metres_per_unit, f"{r.up} ({r.up_from})"
    rec.notes = list(r.notes)
    spans = windows(r.frames, cfg.max_frames, cfg.min_frames, cfg.overlap)
    if not spans:
        rec.reason = (
            f"take too short: {r.frames} frames at {cfg.fps:g} fps ({r.frames / cfg.fps:.2f} s); "
            f"clips need at least {cfg.min_frames + 1}"
        )
        rec.seconds = time.perf_counter() - t0
        return rec
    captions = _captions(src, cfg)
    if info.extra.get("caption_fallback"):
        rec.notes.append(f"caption fallback: {info.extra['caption_fallback']} ({captions[0]!r})")
    group = info.group or Path(src.id_stem).parent.as_posix()
    items: list[tuple[str, np.ndarray, int, bool, list[str]]] = []
    for k, (a, b) in enumerate(spans):
        clip_id = f"{cfg.id_prefix}{src.id_stem}_{k:03d}"
        joints = r.joints[a:b]
        items.append((clip_id, joints, a, False, captions))
        if cfg.mirror:
            mirrored = joints[:, list(MIRROR)] * np.array([-1.0, 1.0, 1.0])
            items.append(("M" + clip_id, mirrored, a, True, [swap_left_right(c) for c in captions]))
    encoded = _encode([it[1] for it in items])
    failures: list[str] = []
    for (clip_id, joints, start, mirrored, caps), feats in zip(items, encoded, strict=True):
        if isinstance(feats, Exception):
            failures.append(f"{clip_id}: {feats}")
            continue
        decoded = np.asarray(kinematics.recover_joints(feats))
        audit = audit_clip(joints, feats, HUMANML3D.target_offsets, decoded=decoded)
        if not audit.max_joint_error_m <= cfg.tolerance_m:
            failures.append(f"{clip_id}: decoded joints are {audit.max_joint_error_m * 100:.2f} cm from the source")
            continue
        _write_clip(out, clip_id, feats, decoded if cfg.write_joints else None, caps)
        rec.clips.append(ClipRecord(clip_id, rec.take, group, len(feats), int(start), mirrored, caps, audit.to_dict()))
    if failures:
        rec.notes.append(f"{len(failures)} clip(s) skipped: " + "; ".join(failures[:5]))
    if rec.clips:
        rec.status = "converted"
    else:
        rec.reason = "no clip survived: " + "; ".join(failures[:3])
    rec.seconds = time.perf_counter() - t0
    return rec


# --- the whole run -------------------------------------------------------------------------------


def _settings(cfg: ConvertConfig, joint_map: JointMap | None) -> dict[str, Any]:
    d = asdict(cfg)
    d["joint_map"] = joint_map.model_dump() if joint_map is not None else None
    d["format_version"] = _FORMAT_VERSION
    return d


def _marker_key(src: _Source, settings: dict[str, Any]) -> str:
    st = src.path.stat()
    payload = {
        "settings": settings,
        "source": str(src.path.resolve()),
        "size": st.st_size,
        "mtime_ns": st.st_mtime_ns,
        "info": asdict(src.info) if src.info else None,
        "sidecar": sidecar_captions(src.path) if src.info is None or not src.info.captions else (),
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()


def _cached(out: Path, src: _Source, key: str) -> FileRecord | None:
    marker = out / _MARKERS / f"{src.id_stem}.json"
    try:
        data = json.loads(marker.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if data.get("key") != key:
        return None
    rec = FileRecord.from_dict(data["record"])
    for c in rec.clips:
        if not (out / layout.MOTION_DIR / f"{c.id}.npy").is_file() or not (out / layout.TEXT_DIR / f"{c.id}.txt").is_file():
            return None
    rec.status = "cached" if rec.status == "converted" else rec.status
    return rec


def _save_marker(out: Path, src: _Source, key: str, rec: FileRecord) -> None:
    write_text_atomic(out / _MARKERS / f"{src.id_stem}.json", json.dumps({"key": key, "record": asdict(rec)}, default=str))


def finish_folder(
    out: Path, records: list[FileRecord], cfg: ConvertConfig, warnings: list[str], keep_splits: bool = False
) -> dict[str, int]:
    """Splits (by take; ``keep_splits``: the clips' own), ``Mean.npy``/``Std.npy`` over the clips."""
    from ikmo.data.stats import mean_std
    from ikmo.skeleton import HUMANML3D

    clips = [c for r in records for c in r.clips]
    if not clips:
        raise DataError(
            f"{out}: no clip was converted; skipped: "
            + "; ".join(f"{Path(r.source).name}: {r.reason}" for r in records if r.status == "skipped")[:2000]
        )
    if not (keep_splits and all(c.split for c in clips)):
        split_of = assign_splits({c.take: c.group for c in clips}, dict(cfg.split_fractions))
        for c in clips:
            c.split = split_of[c.take]
    per_split: dict[str, list[str]] = {s: [] for s, _ in cfg.split_fractions}
    for c in clips:
        per_split.setdefault(c.split, []).append(c.id)
    for name, ids in per_split.items():
        layout.write_split(out / f"{name}.txt", ids)
    layout.write_split(out / "train_val.txt", per_split.get("train", []) + per_split.get("val", []))
    layout.write_split(out / "all.txt", [c.id for c in clips])
    chosen = [c for c in clips if cfg.stats_over == "all" or c.split == "train"] or clips
    mean, std, stat_warnings = mean_std((np.load(out / layout.MOTION_DIR / f"{c.id}.npy") for c in chosen), HUMANML3D)
    warnings.extend(stat_warnings)
    for name, arr in ((layout.MEAN_FILE, mean), (layout.STD_FILE, std)):
        with atomic_path(out / name) as tmp:
            np.save(tmp, arr)
    return {k: len(v) for k, v in per_split.items()}


def convert(
    paths: Iterable[str | os.PathLike[str]] | str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    *,
    config: ConvertConfig | None = None,
    mapping: JointMap | str | os.PathLike[str] | None = None,
    info: Callable[[Path], SourceInfo | None] | None = None,
    progress: bool = True,
    workers: int = 1,
) -> ConvertReport:
    """Convert motion files (or folders of them) into the HumanML3D-style folder ``out_dir``.

    ``mapping``: a :class:`JointMap`, a map file, or the name of a built-in map; without it each
    file's skeleton is recognised by its joint names. ``info`` supplies captions/takes/frame
    rates (default: the corpus metadata found above the paths, see :mod:`ikmo.data.sources`).
    Files that cannot be converted are reported in the result (and ``convert_report.json``),
    never silently dropped.
    """
    from tqdm.auto import tqdm

    from ikmo.data.joint_maps import builtin_map, load_map

    t0 = time.perf_counter()
    cfg = config or ConvertConfig()
    if isinstance(mapping, str | os.PathLike) and not isinstance(mapping, JointMap):
        p = Path(mapping)
        joint_map: JointMap | None = load_map(p) if p.suffix or p.exists() else builtin_map(str(mapping))
    else:
        joint_map = mapping
    arg_list = [paths] if isinstance(paths, str | os.PathLike) else list(paths)
    files, pre_skipped, base = collect_sources(arg_list)
    provider = info or discover([Path(p) for p in arg_list])
    sources = _plan(files, base, provider)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    settings = _settings(cfg, joint_map)
    records: list[FileRecord] = list(pre_skipped)
    todo: list[tuple[_Source, str]] = []
    for src in sources:
        key = _marker_key(src, settings)
        cached = _cached(out, src, key)
        if cached is not None:
            records.append(cached)
        else:
            todo.append((src, key))
    bar = tqdm(total=len(todo), desc="convert", unit="file", disable=not progress or not todo)
    if workers > 1 and len(todo) > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = [(src, key, pool.submit(convert_one, src, cfg, joint_map, out)) for src, key in todo]
            for src, key, fut in futures:
                rec = fut.result()
                _save_marker(out, src, key, rec)
                records.append(rec)
                bar.update(1)
                bar.set_postfix(clips=sum(len(r.clips) for r in records))
    else:
        for src, key in todo:
            bar.set_postfix_str(src.path.name)
            rec = convert_one(src, cfg, joint_map, out)
            _save_marker(out, src, key, rec)
            records.append(rec)
            bar.update(1)
    bar.close()
    order = {str(s.path): i for i, s in enumerate(sources)}
    records.sort(key=lambda r: order.get(r.source, -1))
    warnings = caption_fallback_warnings(records)
    if not any(r.clips for r in records):
        report = ConvertReport(out, records, {}, warnings, time.perf_counter() - t0, settings)
        write_text_atomic(out / layout.REPORT_FILE, json.dumps(report.to_dict(), indent=1, default=str))
    splits = finish_folder(out, records, cfg, warnings)
    report = ConvertReport(out, records, splits, warnings, time.perf_counter() - t0, settings)
    write_text_atomic(out / layout.REPORT_FILE, json.dumps(report.to_dict(), indent=1, default=str))
    return report
