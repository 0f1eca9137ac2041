"""What the converter knows about a source file beyond its motion: captions, take, frame rate.

Providers read the metadata that ships with a corpus: the open corpus's ``manifest.json``
(CMU trial descriptions, the take a clip belongs to, header frame rates known to be wrong)
and the Bandai-Namco label files (``cfg/*_label.txt`` and a ``.json`` beside each clip).
For anything else a ``<name>.txt`` beside the file supplies captions (plain lines or
HumanML3D ``caption#tokens#start#end`` lines); without one the caption template is used.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from ikmo.data.captions import bandai_captions, description_caption, label_caption
from ikmo.data.texts import parse_line
from ikmo.errors import DataError


@dataclass(frozen=True)
class SourceInfo:
    """Metadata of one source file (every field optional)."""

    take: str | None = None  # the unit that splits keep together
    group: str | None = None  # stratum for balanced splits
    captions: tuple[str, ...] = ()
    fps: float | None = None  # the true frame rate when the header's is wrong
    fps_note: str | None = None
    id_stem: str | None = None
    corpus: str | None = None
    license: str | None = None
    asf: Path | None = None
    extra: dict[str, object] = field(default_factory=dict)


InfoProvider = Callable[[Path], "SourceInfo | None"]


class OpenManifest:
    """The open corpus: ``manifest.json`` entries keyed by their path inside the archive."""

    def __init__(self, root: Path, manifest: Path | None = None):
        self.root = Path(root).resolve()
        path = manifest or self.root / "manifest.json"
        try:
            data = json.loads(Path(path).read_text(encoding="utf-8"))
            clips = data["clips"]
            self.clips = {c["path"]: c for c in clips}
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise DataError(f"{path}: not an open-corpus manifest ({e})") from None

    def __call__(self, path: Path) -> SourceInfo | None:
        try:
            rel = Path(path).resolve().relative_to(self.root).as_posix()
        except ValueError:
            return None
        clip = self.clips.get(rel)
        if clip is None:
            return None
        fps_note = None
        fps = None
        header = clip.get("frame_time_header")
        if header and clip.get("fps") and abs(1.0 / header - clip["fps"]) > 0.01 * clip["fps"]:
            fps = float(clip["fps"])
            fps_note = clip.get("note") or f"manifest: {fps:g} fps (header says {1.0 / header:.4g})"
        trial = clip.get("cmu_trial")
        describes = bool(trial) or (rel.startswith("cmu-acrnn-bvh/") and "/" in rel[len("cmu-acrnn-bvh/") :])
        caption = description_caption(clip.get("description", "")) if describes else None
        return SourceInfo(
            take=self._take(rel, clip),
            group=rel.split("/")[0],
            captions=(caption,) if caption else (),
            fps=fps,
            fps_note=fps_note,
            id_stem=re.sub(r"\.[A-Za-z0-9]+$", "", rel),
            corpus="open",
            license=clip.get("license"),
            asf=(self.root / clip["skeleton"]) if clip.get("skeleton") else None,
            extra={"description": clip.get("description", ""), "source": clip.get("source")},
        )

    def _take(self, rel: str, clip: dict) -> str:
        if clip.get("cmu_trial"):
            return f"cmu:{clip['cmu_trial']}"
        m = re.fullmatch(r"cmu-acrnn-bvh/salsa/(\d+)\.bvh", rel)
        if m:
            # Files NN and NN+15 are the two partners of one take (equal frame counts).
            n = int(m.group(1))
            partner = self.clips.get(f"cmu-acrnn-bvh/salsa/{n - 15:02d}.bvh") if n > 15 else None
            if partner is not None and partner.get("frames") == clip.get("frames"):
                n -= 15
            return f"acrnn-salsa:{n:02d}"
        return f"open:{rel}"


class BandaiLabels:
    """Bandai-Namco dataset-2: ``{"content": i, "style": j}`` beside each clip, labels in ``cfg``."""

    _NAME = re.compile(r"dataset-2_(?P<content>[a-z-]+)_(?P<style>[a-z]+)_(?P<n>\d+)")

    def __init__(self, root: Path):
        self.root = Path(root).resolve()
        self.content = self._labels(self.root / "cfg" / "content_label.txt")
        self.style = self._labels(self.root / "cfg" / "style_label.txt")

    @staticmethod
    def _labels(path: Path) -> list[str]:
        try:
            lines = path.read_text(encoding="utf-8").splitlines()
        except OSError as e:
            raise DataError(f"{path}: cannot read the label file ({e.strerror or e})") from None
        return [line.strip().removeprefix("dataset-2_") for line in lines if line.strip()]

    def __call__(self, path: Path) -> SourceInfo | None:
        path = Path(path)
        label = path.with_suffix(".json")
        content = style = None
        fallback = ""
        if label.is_file():
            try:
                data = json.loads(label.read_text(encoding="utf-8"))
                i, j = int(data["content"]), int(data["style"])
            except (ValueError, KeyError, TypeError) as e:
                raise DataError(f"{label}: not a Bandai label file ({{'content': i, 'style': j}}): {e}") from None
            content = self.content[i] if 0 <= i < len(self.content) else f"content {i}"
            style = self.style[j] if 0 <= j < len(self.style) else None
            if style is None:
                fallback = f"style index {j} is not in cfg/style_label.txt"
        else:
            m = self._NAME.fullmatch(path.stem)
            if m:
                content, style = m.group("content"), m.group("style")
            else:
                fallback = "no label file and no label in the file name"
        captions: tuple[str, ...] = ()
        if content and style and not fallback:
            try:
                captions = tuple(bandai_captions(content, style))
            except ValueError as e:  # a label vocabulary other than dataset-2's
                fallback = str(e)
        if fallback or not captions:
            fallback = fallback or "no caption from the labels"
            captions = (label_caption(path.stem, content, style),)
        extra: dict[str, object] = {"content": content, "style": style}
        if fallback:
            extra["caption_fallback"] = f"{fallback}: caption made from the file name and label text"
        return SourceInfo(
            take=f"bandai2:{path.stem}",
            group=f"{content}/{style}" if content else "bandai2",
            captions=captions,
            id_stem=path.stem.removeprefix("dataset-2_"),
            corpus="bandai2",
            license="CC BY-NC 4.0 (Bandai Namco Research Inc.; non-commercial use, attribution required)",
            extra=extra,
        )


def sidecar_captions(path: Path) -> tuple[str, ...]:
    """Captions from ``<name>.txt`` beside ``path`` (plain or HumanML3D lines), or none."""
    txt = Path(path).with_suffix(".txt")
    if not txt.is_file():
        return ()
    out = []
    for i, line in enumerate(txt.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
        if not line.strip():
            continue
        out.append(parse_line(line, txt, i).text if "#" in line else line.strip())
    return tuple(out)


def discover(paths: list[Path]) -> InfoProvider:
    """A provider that recognises the corpora above the given paths (manifest or Bandai cfg)."""
    providers: dict[Path, InfoProvider] = {}
    for p in paths:
        p = Path(p).resolve()
        for d in [p, *p.parents][:6]:
            if d in providers or not d.is_dir():
                continue
            if (d / "manifest.json").is_file():
                try:
                    providers[d] = OpenManifest(d)
                except DataError:
                    continue
            elif (d / "cfg" / "content_label.txt").is_file() and (d / "data").is_dir():
                providers[d] = BandaiLabels(d)

    def info(path: Path) -> SourceInfo | None:
        for provider in providers.values():
            got = provider(path)
            if got is not None:
                return got
        return None

    return info
