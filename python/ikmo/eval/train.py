"""``ikmo train evaluator``: the text-to-motion evaluator trained on any dataset ikmo reads.

Two stages, as Guo et al. train theirs:

1. **Movement encoder** — the convolutional encoder and a mirror decoder reconstruct
   ``window``-frame crops of normalised features (foot contacts dropped); L1 reconstruction
   plus small L1 penalties on the latents' size and their change over time.
2. **Co-embedding** — with the movement encoder frozen, the motion GRU and the text GRU learn
   a shared space by a contrastive loss (margin 10): true (text, motion) pairs are pulled
   together, pairs made by shifting the batch by a random offset are pushed apart. (The
   original draws the offset from ``0..B-2``, so a "negative" batch is sometimes the positive
   one; we draw from ``1..B-1``.)

The checkpoint kept is the one with the lowest validation loss ("finest"). It records the
dataset's fingerprint, so ``ikmo eval`` refuses it on other data.
"""

from __future__ import annotations

import csv
import io
import time
import warnings
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from tqdm.auto import tqdm

from ikmo.errors import DataError
from ikmo.eval.evaluator import PRESETS, Evaluator, dataset_fingerprint, default_evaluator_dir
from ikmo.eval.metrics import r_precision
from ikmo.eval.networks import MovementConvDecoder
from ikmo.eval.words import load_word_vectors
from ikmo.utils.atomic import atomic_path, write_text_atomic


@dataclass(frozen=True)
class EvaluatorTrainConfig:
    """Everything an evaluator training run needs."""

    data: str = ""
    out: str = ""  # default: $IKMO_CACHE/evaluators/<dataset>-<fingerprint>, where ikmo eval looks
    preset: str = "cpu"  # "cpu", "t2m" (the original sizes) or "tiny"
    words: str = "minilm"  # "minilm" (our text encoder) or "glove" (with ``glove``)
    glove: str = ""
    decomp_steps: int = 1000
    match_steps: int = 4000
    batch_size: int = 32
    lr: float = 2e-4
    margin: float = 10.0
    window: int = 24  # frames per crop in stage 1
    lambda_sparsity: float = 0.001
    lambda_smooth: float = 0.001
    eval_every: int = 250
    seed: int = 0
    threads: int = 0  # torch threads; 0 = torch's default

    def __post_init__(self) -> None:
        if self.preset not in PRESETS:
            raise ValueError(f"preset: expected one of {sorted(PRESETS)}, got {self.preset!r}")
        for name in ("decomp_steps", "match_steps", "eval_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: must be positive, got {getattr(self, name)}")
        if self.batch_size < 2:
            raise ValueError(f"batch_size: contrastive training needs at least 2, got {self.batch_size}")
        if self.window < 4 or self.window % 4:
            raise ValueError(f"window: must be a positive multiple of 4 frames, got {self.window}")

    def with_overrides(self, **kw: Any) -> EvaluatorTrainConfig:
        known = {f.name for f in fields(self)}
        unknown = set(kw) - known
        if unknown:
            raise ValueError(f"unknown evaluator training option(s): {sorted(unknown)}")
        return replace(self, **{k: v for k, v in kw.items() if v is not None})


@dataclass
class EvaluatorTrainResult:
    out: Path
    best_val_loss: float
    val_r_precision_top3: float
    seconds: float


def _tokens(item: dict[str, Any]) -> list[str]:
    from ikmo.data.texts import tokenize

    return list(item["tokens"]) if item.get("tokens") else list(tokenize(item["caption"]))


def _batch(ds, idx: np.ndarray, unit: int, pad_to: int) -> tuple[torch.Tensor, list[int], list[list[str]]]:
    """Normalised motions ``[B, T, D]`` zero-padded as the evaluator pads them, lengths, tokens."""
    items = [ds[int(i)] for i in idx]
    lengths = [int(it["length"]) for it in items]
    t = max(max(lengths) + unit, pad_to)
    t += (-t) % unit
    x = torch.zeros(len(items), t, items[0]["motion"].shape[-1])
    for k, it in enumerate(items):
        x[k, : lengths[k]] = it["motion"][: lengths[k]]
    return x, lengths, [_tokens(it) for it in items]


def _windows(ds, rng: np.random.Generator, n: int, window: int) -> torch.Tensor:
    """``n`` random ``window``-frame crops of training motions (normalised)."""
    out = torch.zeros(n, window, len(ds.mean))
    lengths = ds.lengths
    for k in range(n):
        i = int(rng.integers(len(ds)))
        raw = ds.raw_motion(i)
        start = int(rng.integers(0, max(1, lengths[i] - window + 1)))
        seg = raw[start : start + window]
        out[k, : len(seg)] = torch.from_numpy((seg - ds.mean) / ds.std)
    return out


def _contrastive(text: torch.Tensor, motion: torch.Tensor, shift: int, margin: float) -> torch.Tensor:
    pos = F.pairwise_distance(text, motion)
    neg = F.pairwise_distance(text, motion.roll(-shift, dims=0))
    return (pos**2).mean() + (torch.clamp(margin - neg, min=0) ** 2).mean()


def train_evaluator(cfg: EvaluatorTrainConfig, *, progress: bool = True, log=print) -> EvaluatorTrainResult:
    """Train (stage 1 then 2) and save the evaluator with the lowest validation loss."""
    from ikmo.data.dataset import MotionDataset

    t0 = time.time()
    if not cfg.data:
        raise DataError("train evaluator: pass --data DIR (a HumanML3D-style dataset folder)")
    if cfg.threads > 0:
        torch.set_num_threads(cfg.threads)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        train_ds = MotionDataset(cfg.data, "train", seed=cfg.seed, warn=False)
        try:
            val_ds = MotionDataset(cfg.data, "val", seed=cfg.seed + 1, warn=False)
        except (DataError, FileNotFoundError):
            val_ds = None
    if len(train_ds) < cfg.batch_size:
        raise DataError(f"{cfg.data}: the training split has {len(train_ds)} usable motions, fewer than one batch ({cfg.batch_size})")
    fp = dataset_fingerprint(cfg.data)
    out = Path(cfg.out) if cfg.out else default_evaluator_dir(fp)
    words = load_word_vectors(cfg.words, cfg.glove or None)
    ecfg = replace(PRESETS[cfg.preset], feature_dim=train_ds.skeleton.feature_dim, word_source=words.name, dim_word=words.dim)
    torch.manual_seed(cfg.seed)
    ev = Evaluator.build(ecfg, train_ds.mean, train_ds.std, words=words, kind="ikmo", dataset=fp)
    rng = np.random.default_rng(cfg.seed)
    log_rows: list[dict[str, Any]] = []

    # Stage 1: movement autoencoder.
    dec = MovementConvDecoder(ecfg.movement_latent, ecfg.movement_hidden, ecfg.feature_dim - 4)
    enc = ev.movement_encoder
    opt = torch.optim.AdamW([*enc.parameters(), *dec.parameters()], lr=cfg.lr)
    enc.train()
    dec.train()
    bar = tqdm(range(cfg.decomp_steps), desc="evaluator 1/2 movement", disable=not progress, dynamic_ncols=True)
    for step in bar:
        x = _windows(train_ds, rng, cfg.batch_size, cfg.window)[..., :-4]
        z = enc(x)
        recon = dec(z)
        loss = F.l1_loss(recon, x) + cfg.lambda_sparsity * z.abs().mean() + cfg.lambda_smooth * F.l1_loss(z[:, 1:], z[:, :-1])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if (step + 1) % 50 == 0 or step + 1 == cfg.decomp_steps:
            bar.set_postfix(loss=f"{loss.item():.4f}")
            log_rows.append({"stage": "movement", "step": step + 1, "loss": loss.item(), "val_loss": "", "val_r3": ""})
    enc.eval()
    for p in enc.parameters():
        p.requires_grad_(False)

    # Stage 2: contrastive co-embedding.
    params = [*ev.text_encoder.parameters(), *ev.motion_encoder.parameters()]
    opt = torch.optim.AdamW(params, lr=cfg.lr)
    unit = ecfg.unit_length

    def embed(x: torch.Tensor, lengths: list[int], tokens: list[list[str]]) -> tuple[torch.Tensor, torch.Tensor]:
        with torch.no_grad():
            movements = enc(x[..., :-4])
        m_lens = torch.tensor([max(1, n // unit) for n in lengths])
        w, pos, lens = ev.text_inputs(tokens)
        return ev.text_encoder(w, pos, lens), ev.motion_encoder(movements, m_lens)

    val_set = val_ds if val_ds is not None and len(val_ds) >= 2 else train_ds

    def validate() -> tuple[float, float]:
        ev.text_encoder.eval()
        ev.motion_encoder.eval()
        vrng = np.random.default_rng(cfg.seed + 99)
        n = min(len(val_set), 256)
        idx = vrng.permutation(len(val_set))[:n]
        with torch.no_grad():
            t_emb, m_emb = [], []
            for a in range(0, n, 64):
                x, lengths, toks = _batch(val_set, idx[a : a + 64], unit, ecfg.max_motion_length)
                t, m = embed(x, lengths, toks)
                t_emb.append(t)
                m_emb.append(m)
            t_all, m_all = torch.cat(t_emb), torch.cat(m_emb)
            loss = float(_contrastive(t_all, m_all, max(1, n // 2), cfg.margin))
        r3 = r_precision(t_all.numpy(), m_all.numpy(), vrng, min(32, n)).r_precision[2]
        ev.text_encoder.train()
        ev.motion_encoder.train()
        return loss, r3

    best = (float("inf"), float("nan"))
    ev.text_encoder.train()
    ev.motion_encoder.train()
    bar = tqdm(range(cfg.match_steps), desc="evaluator 2/2 text-motion", disable=not progress, dynamic_ncols=True)
    for step in bar:
        idx = rng.choice(len(train_ds), cfg.batch_size, replace=False)
        x, lengths, toks = _batch(train_ds, idx, unit, ecfg.max_motion_length)
        t, m = embed(x, lengths, toks)
        loss = _contrastive(t, m, int(rng.integers(1, cfg.batch_size)), cfg.margin)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        done = step + 1
        if done % cfg.eval_every == 0 or done == cfg.match_steps:
            vloss, vr3 = validate()
            bar.set_postfix(loss=f"{loss.item():.3f}", val=f"{vloss:.3f}", r3=f"{vr3:.3f}")
            log_rows.append({"stage": "text-motion", "step": done, "loss": loss.item(), "val_loss": vloss, "val_r3": vr3})
            if vloss < best[0]:
                best = (vloss, vr3)
                ev.save(out, meta={"train": asdict(cfg), "step": done, "val_loss": vloss, "val_r_precision_top3": vr3,
                                   "val_split": "val" if val_set is val_ds else "train"})
    _write_log(out / "train_log.csv", log_rows)
    _plot(log_rows, out / "train_loss.png")
    log(f"evaluator saved to {out} (validation loss {best[0]:.3f}, R-precision top-3 {best[1]:.3f})")
    return EvaluatorTrainResult(out, best[0], best[1], time.time() - t0)


def _write_log(path: Path, rows: list[dict[str, Any]]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=["stage", "step", "loss", "val_loss", "val_r3"])
    w.writeheader()
    w.writerows(rows)
    write_text_atomic(path, buf.getvalue())


def _plot(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), dpi=110)
    for ax, stage, title in ((axes[0], "movement", "1: movement autoencoder (L1)"), (axes[1], "text-motion", "2: contrastive")):
        r = [x for x in rows if x["stage"] == stage]
        if r:
            ax.plot([x["step"] for x in r], [x["loss"] for x in r], label="train", color="#5b3fa0")
            v = [x for x in r if x["val_loss"] != ""]
            if v:
                ax.plot([x["step"] for x in v], [x["val_loss"] for x in v], label="validation", color="#d1495b")
            ax.set_yscale("log")
        ax.set_title(title)
        ax.set_xlabel("step")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
