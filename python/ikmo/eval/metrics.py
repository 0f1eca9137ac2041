"""The text-to-motion metrics on co-embeddings (Guo et al. 2022, as MDM and OmniControl run them).

* FID: Fréchet distance between Gaussians fitted to generated and real motion embeddings.
* R-precision top-k: in each batch of 32 (text, motion) pairs, how often a text's own motion
  is among its k nearest motions; matching score: the mean distance of the true pairs.
* Diversity: mean distance of ``n`` random pairs of motions (300 in the protocol).
* Multimodality: mean distance between motions generated for the same text (10 pairs).
* Replications: mean ± 1.96·std/√n (the field's 95 % interval).

Randomness comes from an explicit ``numpy.random.Generator``, so every number is seeded.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy import linalg

from ikmo.errors import ShapeError

R_PRECISION_BATCH = 32
DIVERSITY_PAIRS = 300
MULTIMODALITY_PAIRS = 10


def _check_2d(x: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != 2:
        raise ShapeError(f"{name}: expected embeddings [N, dim], got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ShapeError(f"{name}: holds NaN or infinity")
    return arr


def activation_statistics(emb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean ``[dim]`` and covariance ``[dim, dim]`` (rows are samples; ``N-1`` normalisation)."""
    x = _check_2d(emb, "embeddings")
    if x.shape[0] < 2:
        raise ShapeError(f"embeddings: need at least 2 samples for a covariance, got {x.shape[0]}")
    return x.mean(axis=0), np.cov(x, rowvar=False)


def frechet_distance(mu1: np.ndarray, sigma1: np.ndarray, mu2: np.ndarray, sigma2: np.ndarray, eps: float = 1e-6) -> float:
    """``‖μ1−μ2‖² + tr(Σ1 + Σ2 − 2 (Σ1 Σ2)^½)``; a tiny ridge is added when the product's square
    root is singular, and the imaginary round-off of ``sqrtm`` is dropped."""
    mu1, mu2 = np.atleast_1d(mu1).astype(np.float64), np.atleast_1d(mu2).astype(np.float64)
    sigma1, sigma2 = np.atleast_2d(sigma1).astype(np.float64), np.atleast_2d(sigma2).astype(np.float64)
    if mu1.shape != mu2.shape or sigma1.shape != sigma2.shape or sigma1.shape != (mu1.size, mu1.size):
        raise ShapeError(f"frechet_distance: means {mu1.shape}/{mu2.shape} and covariances {sigma1.shape}/{sigma2.shape} differ")
    diff = mu1 - mu2
    covmean = _sqrtm(sigma1 @ sigma2)
    if not np.all(np.isfinite(covmean)):
        offset = np.eye(sigma1.shape[0]) * eps
        covmean = _sqrtm((sigma1 + offset) @ (sigma2 + offset))
    if np.iscomplexobj(covmean):
        covmean = covmean.real
    return float(diff @ diff + np.trace(sigma1) + np.trace(sigma2) - 2 * np.trace(covmean))


def _sqrtm(a: np.ndarray) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a singular product is handled by the caller's ridge
        return np.asarray(linalg.sqrtm(a))


def fid(generated: np.ndarray, real: np.ndarray | tuple[np.ndarray, np.ndarray]) -> float:
    """FID of generated embeddings against real ones (or their precomputed ``(mu, sigma)``)."""
    mu_g, sig_g = activation_statistics(generated)
    mu_r, sig_r = real if isinstance(real, tuple) else activation_statistics(real)
    return frechet_distance(mu_g, sig_g, mu_r, sig_r)


def euclidean_distance_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``[N, M]`` distances between the rows of ``a`` and ``b``."""
    a, b = _check_2d(a, "a"), _check_2d(b, "b")
    d2 = (a**2).sum(1)[:, None] - 2 * a @ b.T + (b**2).sum(1)[None, :]
    return np.sqrt(np.clip(d2, 0, None))


@dataclass(frozen=True)
class Matching:
    """R-precision top-1..k (shares), matching score, and how many pairs/batches made them."""

    r_precision: tuple[float, ...]
    matching_score: float
    pairs: int
    batch_size: int

    @property
    def chance(self) -> tuple[float, ...]:
        """R-precision of random embeddings: k / batch size."""
        return tuple(min(1.0, (k + 1) / self.batch_size) for k in range(len(self.r_precision)))


def r_precision(
    text_emb: np.ndarray,
    motion_emb: np.ndarray,
    rng: np.random.Generator | None = None,
    batch_size: int = R_PRECISION_BATCH,
    top_k: int = 3,
) -> Matching:
    """R-precision and matching score over batches of ``batch_size`` pairs (row i of each
    array is one pair). Pairs are shuffled by ``rng`` (the protocol's shuffled loader) and a
    last incomplete batch is dropped; fewer pairs than one batch make a single smaller batch."""
    t, m = _check_2d(text_emb, "text_emb"), _check_2d(motion_emb, "motion_emb")
    if t.shape != m.shape:
        raise ShapeError(f"r_precision: text {t.shape} and motion {m.shape} embeddings must pair up")
    n = t.shape[0]
    if n < 2:
        raise ShapeError(f"r_precision: need at least 2 pairs, got {n}")
    order = rng.permutation(n) if rng is not None else np.arange(n)
    size = min(batch_size, n)
    hits = np.zeros(top_k)
    score, used = 0.0, 0
    for a in range(0, n - size + 1, size):
        idx = order[a : a + size]
        dist = euclidean_distance_matrix(t[idx], m[idx])
        score += float(np.trace(dist))
        ranks = np.argsort(dist, axis=1)  # texts' nearest motions; the pair is on the diagonal
        found = ranks[:, :top_k] == np.arange(size)[:, None]
        hits += np.cumsum(found, axis=1).astype(bool).sum(axis=0)
        used += size
    return Matching(tuple(float(h / used) for h in hits), score / used, used, size)


def diversity(emb: np.ndarray, rng: np.random.Generator, pairs: int = DIVERSITY_PAIRS) -> float:
    """Mean distance between two independent draws of ``pairs`` motions (without replacement
    within a draw); ``pairs`` is capped at the number of motions."""
    x = _check_2d(emb, "embeddings")
    k = min(pairs, x.shape[0])
    if k < 2:
        raise ShapeError(f"diversity: need at least 2 motions, got {x.shape[0]}")
    first = rng.choice(x.shape[0], k, replace=False)
    second = rng.choice(x.shape[0], k, replace=False)
    return float(np.linalg.norm(x[first] - x[second], axis=1).mean())


def multimodality(emb: np.ndarray, rng: np.random.Generator, pairs: int = MULTIMODALITY_PAIRS) -> float:
    """``emb [texts, repeats, dim]``: mean distance between motions generated for one text, over
    two independent draws of ``pairs`` repeats per text (capped at the repeats)."""
    x = np.asarray(emb, dtype=np.float64)
    if x.ndim != 3 or x.shape[1] < 2:
        raise ShapeError(f"multimodality: expected embeddings [texts, repeats >= 2, dim], got {x.shape}")
    k = min(pairs, x.shape[1])
    first = rng.choice(x.shape[1], k, replace=False)
    second = rng.choice(x.shape[1], k, replace=False)
    return float(np.linalg.norm(x[:, first] - x[:, second], axis=2).mean())


@dataclass(frozen=True)
class Summary:
    """A metric over replications: mean, the 95 % interval half-width, and the values."""

    mean: float
    ci95: float
    values: tuple[float, ...]

    def to_dict(self) -> dict:
        return {"mean": self.mean, "ci95": self.ci95, "values": list(self.values)}


def summarize(values: list[float] | np.ndarray) -> Summary:
    """Mean and ``1.96 · std / √n`` (population std, as the field computes it); NaNs are
    ignored (a metric that does not apply in one replication)."""
    v = np.asarray(values, dtype=np.float64)
    finite = v[np.isfinite(v)]
    if finite.size == 0:
        return Summary(math.nan, math.nan, tuple(float(x) for x in v))
    ci = 1.96 * float(finite.std()) / math.sqrt(finite.size) if finite.size > 1 else math.nan
    return Summary(float(finite.mean()), ci, tuple(float(x) for x in v))
