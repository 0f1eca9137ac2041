"""The evaluator: text and motion co-embeddings for FID, R-precision, matching score,
diversity and multimodality, as in the text-to-motion protocol.

Two kinds load into the same :class:`Evaluator`:

* **ours** — a folder with ``config.json`` and ``evaluator.safetensors`` written by
  ``ikmo train evaluator``; it records the dataset it was trained on (a fingerprint of the
  folder's Mean/Std and training split), so it refuses other data.
* **the original T2M evaluator** — ``text_mot_match/model/finest.tar`` (read with
  ``torch.load(weights_only=True)``), with the GloVe files and the evaluator's feature
  statistics (``t2m_mean.npy``/``t2m_std.npy``, ``kit_*`` for KIT); with it, numbers on real
  HumanML3D are comparable with published ones.

Motions enter de-normalised (the stored features); the evaluator normalises them with its
own statistics, drops the four foot-contact channels, and embeds ``length // 4`` movement
latents, as the original wrapper does.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ikmo.errors import CheckpointError, DataError, MissingResourceError, ShapeError
from ikmo.eval.networks import MotionEncoderBiGRU, MovementConvEncoder, TextEncoderBiGRU
from ikmo.eval.words import POS_TAGS, WordVectors, encode_tokens, load_word_vectors
from ikmo.paths import assets_dir, cache_dir, shared_dir
from ikmo.utils.atomic import atomic_folder

FORMAT = "ikmo-evaluator"
VERSION = 1
CONFIG = "config.json"
WEIGHTS = "evaluator.safetensors"
PARTS = ("movement_encoder", "text_encoder", "motion_encoder")


@dataclass(frozen=True)
class EvaluatorConfig:
    """Sizes of the evaluator. ``PRESETS["t2m"]`` are the original's."""

    feature_dim: int = 263
    word_source: str = "minilm"  # "glove" or an ikmo text encoder name
    dim_word: int = 384
    dim_pos: int = len(POS_TAGS)
    text_hidden: int = 512
    coemb: int = 512
    motion_hidden: int = 1024
    movement_hidden: int = 512
    movement_latent: int = 512
    unit_length: int = 4
    max_text_len: int = 20
    max_motion_length: int = 196  # motions are zero-padded to this many frames, as in the original

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> EvaluatorConfig:
        unknown = set(d) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"evaluator config: unknown keys {sorted(unknown)}")
        return cls(**d)


PRESETS: dict[str, EvaluatorConfig] = {
    # The original evaluator's sizes (with GloVe: dim_word 300).
    "t2m": EvaluatorConfig(text_hidden=512, coemb=512, motion_hidden=1024, movement_hidden=512, movement_latent=512),
    # Trains in about a quarter of an hour on a 2-core CPU (the GRUs dominate: cost ∝ hidden²).
    "cpu": EvaluatorConfig(text_hidden=128, coemb=128, motion_hidden=128, movement_hidden=256, movement_latent=128),
    # For tests: seconds.
    "tiny": EvaluatorConfig(text_hidden=32, coemb=32, motion_hidden=32, movement_hidden=32, movement_latent=32),
}


# --- which dataset an evaluator belongs to -----------------------------------------------------


def dataset_fingerprint(root: str | os.PathLike[str]) -> dict[str, Any]:
    """What identifies a dataset folder for an evaluator: its Mean/Std and its training split."""
    from ikmo.data import layout

    path = layout.check_folder(root)
    h = hashlib.sha256()
    for name in (layout.MEAN_FILE, layout.STD_FILE):
        arr = np.load(path / name, allow_pickle=False).astype(np.float32)
        h.update(arr.tobytes())
    stats = h.hexdigest()
    train = path / "train.txt"
    ids = layout.read_split(train) if train.is_file() else []
    split = hashlib.sha256("\n".join(ids).encode()).hexdigest()
    dim = int(np.load(path / layout.MEAN_FILE, allow_pickle=False).shape[0])
    return {"name": path.resolve().name, "root": str(path.resolve()), "feature_dim": dim, "stats_sha256": stats,
            "train_split_sha256": split, "train_items": len(ids)}


def fingerprint_key(fp: dict[str, Any]) -> str:
    return hashlib.sha256((fp["stats_sha256"] + fp["train_split_sha256"]).encode()).hexdigest()[:12]


def same_dataset(a: dict[str, Any], b: dict[str, Any]) -> bool:
    return a.get("stats_sha256") == b.get("stats_sha256") and a.get("train_split_sha256") == b.get("train_split_sha256")


# --- the evaluator ---------------------------------------------------------------------------


@dataclass
class Evaluator:
    """The three networks, the feature statistics they expect, and the word vectors."""

    cfg: EvaluatorConfig
    movement_encoder: MovementConvEncoder
    text_encoder: TextEncoderBiGRU
    motion_encoder: MotionEncoderBiGRU
    mean: np.ndarray
    std: np.ndarray
    words: WordVectors | None = None
    kind: str = "ikmo"  # "ikmo" (trained by ikmo) or "t2m" (the original checkpoint)
    dataset: dict[str, Any] = field(default_factory=dict)
    source: str = ""
    meta: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def build(cls, cfg: EvaluatorConfig, mean: np.ndarray, std: np.ndarray, **kw: Any) -> Evaluator:
        """Freshly initialised networks of the sizes in ``cfg``."""
        d = cfg.feature_dim - 4
        return cls(
            cfg,
            MovementConvEncoder(d, cfg.movement_hidden, cfg.movement_latent),
            TextEncoderBiGRU(cfg.dim_word, cfg.dim_pos, cfg.text_hidden, cfg.coemb),
            MotionEncoderBiGRU(cfg.movement_latent, cfg.motion_hidden, cfg.coemb),
            np.asarray(mean, dtype=np.float32),
            np.asarray(std, dtype=np.float32),
            **kw,
        )

    def modules(self) -> dict[str, torch.nn.Module]:
        return {"movement_encoder": self.movement_encoder, "text_encoder": self.text_encoder,
                "motion_encoder": self.motion_encoder}

    def eval(self) -> Evaluator:
        for m in self.modules().values():
            m.eval()
        return self

    @property
    def identity(self) -> str:
        """A short hash of the weights and statistics (keys caches of embeddings)."""
        h = hashlib.sha256()
        for name, module in self.modules().items():
            for k, v in sorted(module.state_dict().items()):
                h.update(f"{name}.{k}".encode())
                h.update(v.detach().float().numpy().tobytes())
        h.update(self.mean.tobytes())
        h.update(self.std.tobytes())
        h.update(self.cfg.word_source.encode())
        return h.hexdigest()[:16]

    # --- inputs --------------------------------------------------------------------------------

    def motion_batch(self, features: list[np.ndarray] | np.ndarray, lengths: list[int] | np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """De-normalised features (a list of ``[T_i, D]`` or a padded ``[B, T, D]``) → the
        normalised, zero-padded ``[B, T', D-4]`` input and the lengths in movement latents."""
        lengths = [int(n) for n in lengths]
        seqs = [np.asarray(features[i])[: lengths[i]] for i in range(len(lengths))]
        for i, s in enumerate(seqs):
            if s.ndim != 2 or s.shape[1] != self.cfg.feature_dim:
                raise ShapeError(f"motion {i}: expected [T, {self.cfg.feature_dim}] features for this evaluator, got {s.shape}")
            if s.shape[0] < lengths[i]:
                raise ShapeError(f"motion {i}: has {s.shape[0]} frames, its length says {lengths[i]}")
        unit = self.cfg.unit_length
        # Padding to a fixed length (the original's 196 frames) makes an embedding independent
        # of the batch it is computed in: the last movement latents see the padding.
        t_max = max(max(lengths) + unit, self.cfg.max_motion_length)
        t_max += (-t_max) % unit
        x = np.zeros((len(seqs), t_max, self.cfg.feature_dim - 4), dtype=np.float32)
        for i, s in enumerate(seqs):
            x[i, : len(s)] = ((s - self.mean) / self.std)[:, :-4]
        m_lens = torch.tensor([max(1, n // unit) for n in lengths])
        return torch.from_numpy(x), m_lens

    @torch.no_grad()
    def embed_motions(self, features, lengths, batch_size: int = 256) -> np.ndarray:
        """Motion co-embeddings ``[B, coemb]`` of de-normalised features."""
        self.eval()
        out = []
        n = len(lengths)
        for a in range(0, n, batch_size):
            x, m_lens = self.motion_batch(features[a : a + batch_size], lengths[a : a + batch_size])
            movements = self.movement_encoder(x)
            out.append(self.motion_encoder(movements, m_lens).numpy())
        return np.concatenate(out) if out else np.zeros((0, self.cfg.coemb), dtype=np.float32)

    def text_inputs(self, tokens: list[list[str]]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        if self.words is None:
            raise MissingResourceError("this evaluator has no word vectors loaded")
        embs, pos, lens = encode_tokens(tokens, self.words, self.cfg.max_text_len)
        if embs.shape[-1] != self.cfg.dim_word:
            raise ShapeError(f"word vectors {self.words.name!r} are {embs.shape[-1]}-d; the evaluator expects {self.cfg.dim_word}-d")
        return torch.from_numpy(embs), torch.from_numpy(pos), torch.from_numpy(lens)

    @torch.no_grad()
    def embed_texts(self, tokens: list[list[str]], batch_size: int = 512) -> np.ndarray:
        """Text co-embeddings ``[B, coemb]`` of ``word/POS`` token lists."""
        self.eval()
        out = []
        for a in range(0, len(tokens), batch_size):
            embs, pos, lens = self.text_inputs(tokens[a : a + batch_size])
            out.append(self.text_encoder(embs, pos, lens).numpy())
        return np.concatenate(out) if out else np.zeros((0, self.cfg.coemb), dtype=np.float32)

    # --- files ---------------------------------------------------------------------------------

    def save(self, path: str | os.PathLike[str], meta: dict[str, Any] | None = None) -> Path:
        """Write ``config.json`` + ``evaluator.safetensors`` into the folder ``path`` atomically."""
        from safetensors.torch import save_file

        path = Path(path)
        tensors = {f"{name}.{k}": v.detach().contiguous() for name, m in self.modules().items() for k, v in m.state_dict().items()}
        tensors["stats.mean"] = torch.from_numpy(self.mean.copy())
        tensors["stats.std"] = torch.from_numpy(self.std.copy())
        config = {"format": FORMAT, "version": VERSION, "config": self.cfg.to_dict(), "dataset": self.dataset,
                  "meta": {**self.meta, **(meta or {})}}
        with atomic_folder(path) as tmp:
            save_file(tensors, str(tmp / WEIGHTS), metadata={"format": FORMAT})
            (tmp / CONFIG).write_text(json.dumps(config, indent=2))
        return path


def _load_state(module: torch.nn.Module, state: dict[str, torch.Tensor], part: str, where: Path) -> None:
    from ikmo.utils.weights import load_checked

    load_checked(module, state, where, f"the {part} weights do not fit the evaluator architecture")


def load_evaluator(path: str | os.PathLike[str], *, glove_dir: str | Path | None = None, load_words: bool = True) -> Evaluator:
    """An evaluator folder written by ``ikmo train evaluator``."""
    from ikmo.utils.weights import feature_stats, read_weights_folder

    folder = Path(path)
    if folder.is_file() and folder.suffix == ".tar":
        raise CheckpointError(f"{folder}: an original T2M checkpoint; load it with load_t2m (ikmo eval --t2m-evaluator)")
    if folder.exists() and not folder.is_dir():
        raise CheckpointError(f"{folder}: no such evaluator folder")
    raw, tensors = read_weights_folder(
        folder, config_name=CONFIG, weights_name=WEIGHTS, fmt=FORMAT, version=VERSION, what="evaluator"
    )
    cfg_path, w_path = folder / CONFIG, folder / WEIGHTS
    try:
        cfg = EvaluatorConfig.from_dict(raw["config"])
    except (KeyError, TypeError, ValueError) as e:
        raise CheckpointError(f"{cfg_path}: bad evaluator config: {e}") from None
    mean, std = feature_stats(tensors, cfg.feature_dim, w_path)
    ev = Evaluator.build(cfg, mean.numpy(), std.numpy(), kind="ikmo",
                         dataset=raw.get("dataset", {}), source=str(folder), meta=raw.get("meta", {}))
    for name, module in ev.modules().items():
        _load_state(module, {k[len(name) + 1 :]: v for k, v in tensors.items() if k.startswith(name + ".")}, name, w_path)
    if load_words:
        ev.words = load_word_vectors(cfg.word_source, glove_dir)
        if ev.words.dim != cfg.dim_word:
            raise CheckpointError(f"{folder}: trained with {cfg.dim_word}-d word vectors, {cfg.word_source!r} gives {ev.words.dim}-d")
    return ev.eval()


# --- the original T2M evaluator --------------------------------------------------------------

T2M_CHECKPOINT = Path("text_mot_match") / "model" / "finest.tar"


def _find_t2m_file(path: Path) -> Path:
    if path.is_file():
        return path
    for candidate in (path / T2M_CHECKPOINT, path / "model" / "finest.tar", path / "finest.tar"):
        if candidate.is_file():
            return candidate
    raise MissingResourceError(
        f"{path}: no T2M evaluator checkpoint (looked for {path / T2M_CHECKPOINT}, {path / 'model' / 'finest.tar'} "
        f"and {path / 'finest.tar'}); pass the original text-to-motion 'finest.tar'"
    )


def _stats_files(dim: int, stats_dir: Path | None, checkpoint: Path) -> tuple[Path, Path]:
    prefix = {263: "t2m", 251: "kit"}.get(dim, "t2m")
    folders: list[Path] = []
    if stats_dir is not None:
        folders.append(stats_dir)
    folders += [checkpoint.parent, checkpoint.parent.parent, checkpoint.parent.parent.parent]
    if (shared := shared_dir()) is not None:
        folders.append(shared / "reference" / "omnicontrol")
    tried = []
    for folder in folders:
        for m, s in ((f"{prefix}_mean.npy", f"{prefix}_std.npy"), ("mean.npy", "std.npy"), ("Mean.npy", "Std.npy")):
            tried.append(str(folder / m))
            if (folder / m).is_file() and (folder / s).is_file():
                return folder / m, folder / s
        if stats_dir is not None and folder == stats_dir:
            break
    raise MissingResourceError(
        f"the T2M evaluator's feature statistics ({prefix}_mean.npy and {prefix}_std.npy, ({dim},)) were not found; "
        f"looked for {', '.join(tried[:6])}; pass --t2m-stats DIR"
    )


def load_t2m(
    checkpoint: str | os.PathLike[str],
    *,
    glove_dir: str | os.PathLike[str] | None,
    stats_dir: str | os.PathLike[str] | None = None,
) -> Evaluator:
    """The original text-to-motion evaluator (``finest.tar``), its GloVe files and statistics."""
    path = _find_t2m_file(Path(checkpoint))
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises UnpicklingError, RuntimeError, ...
        raise CheckpointError(f"{path}: cannot read as a weights-only torch checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(ckpt, dict) or any(p not in ckpt for p in PARTS):
        keys = sorted(ckpt)[:8] if isinstance(ckpt, dict) else type(ckpt).__name__
        raise CheckpointError(f"{path}: expected the keys {', '.join(PARTS)} of a T2M text_mot_match checkpoint, got {keys}")
    for p in PARTS:
        if not isinstance(ckpt[p], dict):
            raise CheckpointError(f"{path}: {p} is a {type(ckpt[p]).__name__}, expected a state dict")
    states = {p: dict(t2m_key_map(p, ckpt[p])) for p in PARTS}
    try:
        conv0 = states["movement_encoder"]["main.0.weight"]
        conv1 = states["movement_encoder"]["main.3.weight"]
        pos = states["text_encoder"]["pos_emb.weight"]
        t_in = states["text_encoder"]["input_emb.weight"]
        t_out = states["text_encoder"]["output_net.3.weight"]
        m_in = states["motion_encoder"]["input_emb.weight"]
    except (KeyError, TypeError) as e:
        raise CheckpointError(f"{path}: not the T2M evaluator architecture (no {e} weight)") from None
    cfg = EvaluatorConfig(
        feature_dim=int(conv0.shape[1]) + 4,
        word_source="glove",
        dim_word=int(pos.shape[0]),
        dim_pos=int(pos.shape[1]),
        text_hidden=int(t_in.shape[0]),
        coemb=int(t_out.shape[0]),
        motion_hidden=int(m_in.shape[0]),
        movement_hidden=int(conv0.shape[0]),
        movement_latent=int(conv1.shape[0]),
    )
    if cfg.dim_pos != len(POS_TAGS):
        raise CheckpointError(f"{path}: POS one-hots are {cfg.dim_pos}-d, expected {len(POS_TAGS)}")
    mean_path, std_path = _stats_files(cfg.feature_dim, Path(stats_dir) if stats_dir else None, path)
    mean, std = (np.load(p, allow_pickle=False).astype(np.float32) for p in (mean_path, std_path))
    for p, arr in ((mean_path, mean), (std_path, std)):
        if arr.shape != (cfg.feature_dim,):
            raise DataError(f"{p}: shape {arr.shape}, but the evaluator in {path} reads {cfg.feature_dim}-dim features")
    ev = Evaluator.build(cfg, mean, std, kind="t2m", source=str(path),
                         meta={"stats": [str(mean_path), str(std_path)], "epoch": _scalar(ckpt.get("epoch"))})
    for name, module in ev.modules().items():
        _load_state(module, states[name], name, path)
    words = load_word_vectors("glove", glove_dir)
    if words.dim != cfg.dim_word:
        raise CheckpointError(f"{path}: the text encoder takes {cfg.dim_word}-d word vectors, the GloVe files hold {words.dim}-d")
    ev.words = words
    return ev.eval()


def _scalar(v: Any) -> Any:
    return v.item() if isinstance(v, torch.Tensor) and v.numel() == 1 else v if isinstance(v, (int, float)) else None


def t2m_key_map(part: str, state: dict[str, torch.Tensor]):
    """Original key → ours. Identity by construction of :mod:`ikmo.eval.networks`; listed so a
    renamed module shows up here, and ``module.`` prefixes of DataParallel saves are dropped."""
    for key, value in state.items():
        if not isinstance(value, torch.Tensor):
            raise CheckpointError(f"{part}.{key}: expected a tensor, got {type(value).__name__}")
        yield key.removeprefix("module."), value


# --- where evaluators are found --------------------------------------------------------------


def default_evaluator_dir(fp: dict[str, Any]) -> Path:
    """Where ``ikmo train evaluator`` puts the evaluator of a dataset by default."""
    return cache_dir() / "evaluators" / f"{fp['name']}-{fingerprint_key(fp)}"


def find_evaluator(data: str | os.PathLike[str], explicit: str | os.PathLike[str] | None = None, **load_kw: Any) -> Evaluator:
    """The evaluator for the dataset ``data``: ``explicit``, ``$IKMO_EVALUATOR``, the shipped
    ``assets/evaluator``, or the cache folder ``ikmo train evaluator`` writes by default; one
    trained on another dataset is refused."""
    fp = dataset_fingerprint(data)
    candidates: list[tuple[Path, bool]] = []  # (folder, chosen by the user)
    if explicit is not None:
        candidates = [(Path(explicit), True)]
    else:
        if env := os.environ.get("IKMO_EVALUATOR"):
            candidates.append((Path(env), True))
        candidates += [(assets_dir() / "evaluator", False), (default_evaluator_dir(fp), False)]
    for c, chosen in candidates:
        if not (c / CONFIG).is_file() and not chosen:
            continue
        ev = load_evaluator(c, **load_kw)  # a folder the user named gets its specific error
        if ev.cfg.feature_dim != fp["feature_dim"]:
            raise CheckpointError(
                f"evaluator {c} reads {ev.cfg.feature_dim}-dim features, but {data} holds {fp['feature_dim']}-dim ones "
                f"({Path(data) / 'Mean.npy'})"
            )
        if same_dataset(ev.dataset, fp):
            return ev
        if chosen:
            raise CheckpointError(
                f"evaluator {c} was trained on another dataset ({ev.dataset.get('name', '?')} at {ev.dataset.get('root', '?')}, "
                f"{ev.dataset.get('train_items', '?')} training ids); {data} has other statistics or another training split. "
                f"Train one for it with `ikmo train evaluator --data {data}`"
            )
    looked = ", ".join(str(c) for c, _ in candidates)
    raise MissingResourceError(
        f"no evaluator trained on {data} (looked in {looked}); train one with `ikmo train evaluator --data {data}` "
        "or pass --evaluator DIR (or --t2m-evaluator for the original T2M checkpoint)"
    )


def with_dataset(ev: Evaluator, fp: dict[str, Any]) -> Evaluator:
    return replace(ev, dataset=fp)
