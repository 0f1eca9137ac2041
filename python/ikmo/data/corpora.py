"""``ikmo data prepare``: the shared corpora → ready HumanML3D-style folders in the cache.

``<source>/open/open-mocap.tar.xz`` (CMU-derived, permissive terms) and
``<source>/bandai2/bandai2-bvh.tar.xz`` (CC BY-NC 4.0) are checked against their
``SHA256SUMS``, unpacked once under ``<out>/sources/``, and converted with their metadata
(CMU trial descriptions and takes from ``manifest.json``; Bandai content × style labels)
into ``<out>/open`` and ``<out>/bandai2``. Asking for both also builds ``<out>/open+bandai2``:
the union (hard links, no copies), with the per-corpus splits kept and Mean/Std over the
union. Converted copies of the non-commercial corpus stay in the user's cache: they are
built at run time, never shipped.
"""

from __future__ import annotations

import json
import os
import shutil
import tarfile
import tempfile
from dataclasses import asdict, replace
from pathlib import Path

from ikmo.data import layout
from ikmo.data.converter import ConvertConfig, ConvertReport, FileRecord, convert, finish_folder
from ikmo.data.sources import BandaiLabels, OpenManifest
from ikmo.errors import DataError, MissingResourceError
from ikmo.paths import cache_dir, shared_dir
from ikmo.utils.atomic import write_text_atomic
from ikmo.utils.digest import file_sha256

CORPORA = ("open", "bandai2")
_ARCHIVES = {"open": "open-mocap.tar.xz", "bandai2": "bandai2-bvh.tar.xz"}
_OPEN_META = ("manifest.json", "ATTRIBUTION.md", "README.md")
_BANDAI_ROOT = "dataset/Bandai-Namco-Research-Motiondataset-2"

BANDAI_NOTICE = """# Licence of this folder's Bandai-Namco clips

Converted at run time from Bandai-Namco-Research-Motiondataset-2
(https://github.com/BandaiNamcoResearchInc/Bandai-Namco-Research-Motiondataset, commit
74ead3ba1ae4696404e6086233779f60de8bf9ef), (c) 2022 Bandai Namco Research Inc.,
licensed CC BY-NC 4.0: non-commercial use only, with attribution. Cite: M. Kobayashi,
C.-C. Liao, K. Inoue, S. Yojima, M. Takahashi, "Motion Capture Dataset for Practical Use of
AI-based Motion Editing and Stylization", arXiv:2306.08861 (2023). These files are an
adaptation (retargeted, resampled, re-encoded as HumanML3D features); do not redistribute
them under other terms.
"""

OPEN_NOTICE = """# Licence of this folder's open-corpus clips

Converted from ikmo's open corpus: CMU Graphics Lab Motion Capture Database recordings
(mocap.cs.cmu.edu terms) in MIT-licensed containers. ATTRIBUTION.md (copied beside this
file) names the source repository, commit and path of every file.
"""


def default_source() -> Path:
    shared = shared_dir()
    if shared is None:
        raise MissingResourceError(
            "ikmo data prepare needs the corpora folder (with open/ and bandai2/); pass --source DIR or set IKMO_SHARED"
        )
    return shared / "data"


def _expected_sha(folder: Path, archive: str) -> str | None:
    sums = folder / "SHA256SUMS"
    if not sums.is_file():
        return None
    for line in sums.read_text(encoding="utf-8").splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[1].lstrip("*") == archive:
            return parts[0].lower()
    return None


def unpack(source: Path, name: str, dest_root: Path, progress: bool = True) -> Path:
    """Unpack ``<source>/<name>/<archive>`` into ``dest_root/<name>`` once (checksum-verified)."""
    folder = source / name
    archive = folder / _ARCHIVES[name]
    if not archive.is_file():
        raise MissingResourceError(f"corpus {name!r}: {archive} not found (looked in {folder})")
    dest = dest_root / name
    marker = dest / ".unpacked.json"
    stamp = {"archive": str(archive.resolve()), "size": archive.stat().st_size, "mtime_ns": archive.stat().st_mtime_ns}
    try:
        if json.loads(marker.read_text(encoding="utf-8")) == stamp:
            return dest
    except (OSError, ValueError):
        pass
    want = _expected_sha(folder, archive.name)
    if want is not None:
        got = file_sha256(archive)
        if got != want:
            raise DataError(f"{archive}: SHA-256 {got} does not match {folder / 'SHA256SUMS'} ({want}); the archive is damaged")
    dest_root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{name}.", dir=dest_root))
    try:
        from tqdm.auto import tqdm

        with tarfile.open(archive, "r:xz") as tf:
            members = tqdm(tf, desc=f"unpack {name}", unit="file", disable=not progress)
            for member in members:
                tf.extract(member, tmp, filter="data")
        if name == "open":
            for meta in _OPEN_META:
                if (folder / meta).is_file():
                    shutil.copy2(folder / meta, tmp / meta)
        write_text_atomic(tmp / ".unpacked.json", json.dumps(stamp))
        if dest.exists():
            shutil.rmtree(dest)
        os.replace(tmp, dest)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return dest


def _sample(files: list[Path], n: int | None) -> list[Path]:
    """``n`` files spread evenly over the sorted list (every content × style pair is reached)."""
    if n is None or n >= len(files):
        return files
    if n <= 0:
        raise DataError(f"sample must be positive, got {n}")
    step = len(files) / n
    return [files[int(i * step)] for i in range(n)]


def _convert_corpus(
    name: str, unpacked: Path, out: Path, cfg: ConvertConfig, sample: int | None, progress: bool, workers: int
) -> ConvertReport:
    if name == "open":
        provider = OpenManifest(unpacked)
        files = [unpacked / p for p in sorted(provider.clips)]
        notice = OPEN_NOTICE
    else:
        root = unpacked / _BANDAI_ROOT
        if not root.is_dir():
            raise DataError(f"{unpacked}: the Bandai archive does not hold {_BANDAI_ROOT}")
        provider = BandaiLabels(root)  # type: ignore[assignment]
        files = sorted((root / "data").glob("*.bvh"))
        notice = BANDAI_NOTICE
    missing = [f for f in files if not f.is_file()]
    if missing:
        raise DataError(f"corpus {name!r}: {len(missing)} files of its metadata are missing, e.g. {missing[0]}")
    files = _sample(files, sample)
    report = convert(files, out, config=replace(cfg, id_prefix=f"{name}_"), info=provider, progress=progress, workers=workers)
    write_text_atomic(out / "LICENSE-DATA.md", notice)
    if name == "open" and (unpacked / "ATTRIBUTION.md").is_file():
        shutil.copy2(unpacked / "ATTRIBUTION.md", out / "ATTRIBUTION.md")
    return report


def _link(src: Path, dst: Path) -> None:
    if dst.exists():
        if dst.stat().st_ino == src.stat().st_ino:
            return
        dst.unlink()
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def combine(folders: dict[str, Path], reports: dict[str, ConvertReport], out: Path, cfg: ConvertConfig) -> Path:
    """One folder holding every clip of ``folders`` (hard links), their splits, Mean/Std over all."""
    out.mkdir(parents=True, exist_ok=True)
    records: list[FileRecord] = []
    for name, folder in folders.items():
        for rec in reports[name].files:
            for clip in rec.clips:
                for sub, ext in ((layout.MOTION_DIR, ".npy"), (layout.JOINTS_DIR, ".npy"), (layout.TEXT_DIR, ".txt")):
                    src = folder / sub / f"{clip.id}{ext}"
                    if src.is_file():
                        _link(src, out / sub / f"{clip.id}{ext}")
            records.append(rec)
    warnings: list[str] = []
    splits = finish_folder(out, records, cfg, warnings, keep_splits=True)
    summary = {
        "combined_from": {k: str(v) for k, v in folders.items()},
        "clips": sum(len(r.clips) for r in records),
        "frames": sum(c.frames for r in records for c in r.clips),
        "splits": splits,
        "warnings": warnings,
        "files": [asdict(r) for r in records],
    }
    write_text_atomic(out / layout.REPORT_FILE, json.dumps(summary, indent=1, default=str))
    notices = [(folders[n] / "LICENSE-DATA.md").read_text(encoding="utf-8") for n in folders if (folders[n] / "LICENSE-DATA.md").is_file()]
    write_text_atomic(out / "LICENSE-DATA.md", "\n".join(notices))
    if "open" in folders and (folders["open"] / "ATTRIBUTION.md").is_file():
        shutil.copy2(folders["open"] / "ATTRIBUTION.md", out / "ATTRIBUTION.md")
    return out


def prepare(
    source: str | os.PathLike[str] | None = None,
    out: str | os.PathLike[str] | None = None,
    corpora: tuple[str, ...] | list[str] = CORPORA,
    *,
    mirror: bool = True,
    sample: int | None = None,
    config: ConvertConfig | None = None,
    progress: bool = True,
    workers: int = 1,
) -> Path:
    """Build the corpora's HumanML3D-style folders; return the one for ``corpora`` together.

    ``prepare(corpora=("open",))`` → ``<cache>/data/open`` (permissive terms only);
    ``prepare()`` → ``<cache>/data/open+bandai2`` (the default training set: CC BY-NC parts).
    ``sample`` converts only that many files per corpus (spread evenly), into ``<name>-sample<N>``.
    Re-running reuses what is already unpacked and converted.
    """
    names = tuple(dict.fromkeys(corpora))
    unknown = [c for c in names if c not in CORPORA]
    if unknown or not names:
        raise DataError(f"unknown corpus {', '.join(unknown) or '(none given)'}; choose from {', '.join(CORPORA)}")
    src = Path(source) if source is not None else default_source()
    if not src.is_dir():
        raise MissingResourceError(f"corpora folder {src} not found (it should hold {', '.join(n + '/' for n in names)})")
    root = Path(out) if out is not None else cache_dir() / "data"
    cfg = replace(config or ConvertConfig(), mirror=mirror)
    suffix = f"-sample{sample}" if sample is not None else ""
    folders: dict[str, Path] = {}
    reports: dict[str, ConvertReport] = {}
    for name in names:
        unpacked = unpack(src, name, root / "sources", progress=progress)
        folders[name] = root / f"{name}{suffix}"
        reports[name] = _convert_corpus(name, unpacked, folders[name], cfg, sample, progress, workers)
    if len(names) == 1:
        return folders[names[0]]
    return combine(folders, reports, root / ("+".join(names) + suffix), cfg)
