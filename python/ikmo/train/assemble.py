"""Package trained runs into one shippable checkpoint: the main IKMo model plus ControlNet
variants (ablation baselines) that share its frozen base, stored in float16."""

from __future__ import annotations

from pathlib import Path

from ikmo.errors import CheckpointError
from ikmo.model.checkpoint import Checkpoint


def assemble(main: str | Path, out: str | Path, variants: dict[str, str | Path] | None = None, *, half: bool = True, card: str | Path | None = None) -> Path:
    """Write ``main`` (an IKMo checkpoint) to ``out`` with each of ``variants`` (name → checkpoint
    trained on the same base) under ``out/variants/``; copy ``card`` as ``MODEL_CARD.md``."""
    ckpt = Checkpoint.load(main)
    if ckpt.controlnet is None:
        raise CheckpointError(f"{main}: a shippable model needs a ControlNet (this is a {ckpt.kind} checkpoint)")
    out = Path(out)
    card_text = Path(card).read_text() if card is not None else None
    if card_text is None and (out / "MODEL_CARD.md").is_file():
        card_text = (out / "MODEL_CARD.md").read_text()
    ckpt.meta = {**ckpt.meta, "source": out.name, "data": portable_data_path(ckpt.meta.get("data", ""))}
    ckpt.save(out, half=half)
    for name, path in (variants or {}).items():
        ckpt.add_variant(out, name, Checkpoint.load(path), half=half)
    if card_text is not None:
        (out / "MODEL_CARD.md").write_text(card_text)
    return out


def portable_data_path(recorded: str) -> str:
    """A training folder under this machine's ikmo cache as ``$IKMO_CACHE/data/NAME``, so a
    shipped checkpoint names its data without this machine's home directory (evaluation
    looks the name up in the user's cache)."""
    from ikmo.paths import cache_dir

    if recorded and Path(recorded).resolve().parent == (cache_dir() / "data").resolve():
        return f"$IKMO_CACHE/data/{Path(recorded).name}"
    return recorded


def folder_size(path: str | Path) -> int:
    """Bytes under ``path``."""
    return sum(p.stat().st_size for p in Path(path).rglob("*") if p.is_file())


__all__ = ["assemble", "folder_size"]
