"""Package trained runs into one shippable checkpoint: the main IKMo model plus ControlNet
variants (ablation baselines) that share its frozen base, stored in float16."""

from __future__ import annotations

from pathlib import Path

from ikmo.errors import CheckpointError
from ikmo.model.checkpoint import Checkpoint
from ikmo.utils.atomic import atomic_folder


def assemble(
    main: str | Path,
    out: str | Path,
    variants: dict[str, str | Path] | None = None,
    *,
    half: bool = True,
    card: str | Path | None = None,
    keep_variants: bool = False,
) -> Path:
    """Write ``main`` (an IKMo checkpoint) to ``out`` with each of ``variants`` (name → checkpoint
    trained on the same base) under ``out/variants/``; copy ``card`` as ``MODEL_CARD.md``.

    ``keep_variants`` carries over the variants already stored in ``out`` that ``variants`` does
    not name (read before the folder is rewritten), so a new main model can replace the old one
    without retraining its baselines; they must share the new model's base."""
    ckpt = Checkpoint.load(main)
    if ckpt.controlnet is None:
        raise CheckpointError(f"{main}: a shippable model needs a ControlNet (this is a {ckpt.kind} checkpoint)")
    out = Path(out)
    kept = _stored_variants(out, ckpt, skip=set(variants or {})) if keep_variants else {}
    card_text = Path(card).read_text() if card is not None else None
    if card_text is None and (out / "MODEL_CARD.md").is_file():
        card_text = (out / "MODEL_CARD.md").read_text()
    ckpt.meta = {**ckpt.meta, "source": out.name, "data": portable_data_path(ckpt.meta.get("data", ""))}
    with atomic_folder(out) as staging:  # the whole package or, on any error, the old folder untouched
        ckpt.save(staging, half=half)
        for name, files in kept.items():
            (staging / "variants" / name).mkdir(parents=True)
            for file, data in files.items():
                (staging / "variants" / name / file).write_bytes(data)
        for name, path in (variants or {}).items():
            ckpt.add_variant(staging, name, Checkpoint.load(path), half=half)
        if card_text is not None:
            (staging / "MODEL_CARD.md").write_text(card_text)
    return out


def _stored_variants(folder: Path, new_main: Checkpoint, skip: set[str]) -> dict[str, dict[str, bytes]]:
    """The files of each variant stored in ``folder`` (except ``skip``), read before the folder
    is rewritten so they go back byte for byte, with their own training records. They were
    trained on the base of the main model stored there, so ``new_main`` must have that base."""
    names = [n for n in Checkpoint.variants(folder) if n not in skip] if folder.is_dir() else []
    if names and not new_main.shares_base(Checkpoint.load(folder), half=True):
        raise CheckpointError(f"{folder}: its variants ({', '.join(names)}) were trained on another base than the new "
                              "main model's; retrain them on its base or leave out --keep-variants")
    return {n: {p.name: p.read_bytes() for p in (folder / "variants" / n).iterdir() if p.is_file()} for n in names}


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
