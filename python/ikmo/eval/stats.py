"""Statistics of an evaluation: distribution metrics of one set of motions (FID, KID,
diversity, R-precision over distinct-content batches), intervals by bootstrapping the
motions, paired comparisons between methods, and the Holm correction.

Every row of a report holds the same motions (same items, captions, control frames and initial
noise per seed), so a bootstrap replicate draws one set of motion indices and applies it to
every row: the difference of two rows' replicates is the paired difference's replicate.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy import linalg

from ikmo.eval import metrics as M
from ikmo.eval.selection import content_batch_draws

#: Metrics computed on a whole set of motions (a motion has no value of its own).
DISTRIBUTION_KEYS = ("fid", "kid", "diversity")
#: Metrics of one (text, motion) pair inside its R-precision batch.
MATCH_KEYS = ("r_precision_top1", "r_precision_top2", "r_precision_top3", "matching_score")


class Reference:
    """The real test motions' embeddings: the FID Gaussian (with its covariance's square root
    precomputed, so each FID is one symmetric eigendecomposition) and KID's sample."""

    def __init__(self, emb: np.ndarray) -> None:
        self.emb = np.asarray(emb, dtype=np.float64)
        self.mu, self.sigma = M.activation_statistics(self.emb)
        root = np.real(linalg.sqrtm(self.sigma))
        self.sigma_root = (root + root.T) / 2
        m, d = self.emb.shape
        kyy = (self.emb @ self.emb.T / d + 1) ** 3
        self._kyy = float((kyy.sum() - np.trace(kyy)) / (m * (m - 1)))

    def fid(self, emb: np.ndarray) -> float:
        """``‖μ−μr‖² + tr Σ + tr Σr − 2 tr (Σr½ Σ Σr½)½`` (equal to ``metrics.fid``)."""
        mu, sigma = M.activation_statistics(emb)
        inner = self.sigma_root @ sigma @ self.sigma_root
        eig = np.clip(np.linalg.eigvalsh((inner + inner.T) / 2), 0, None)
        d = mu - self.mu
        return float(d @ d + np.trace(sigma) + np.trace(self.sigma) - 2 * np.sqrt(eig).sum())

    def kid(self, emb: np.ndarray) -> float:
        """:func:`kid` against the reference, its reference-only term computed once."""
        x = np.asarray(emb, dtype=np.float64)
        n, d = x.shape
        if n < 2:
            raise ValueError(f"kid: need at least 2 motions, got {n}")
        kxx = (x @ x.T / d + 1) ** 3
        kxy = (x @ self.emb.T / d + 1) ** 3
        return float((kxx.sum() - np.trace(kxx)) / (n * (n - 1)) + self._kyy - 2 * kxy.mean())


def kid(x: np.ndarray, y: np.ndarray) -> float:
    """Kernel Inception Distance: the unbiased MMD² between two sets of embeddings with the
    cubic polynomial kernel ``(x·y / d + 1)³`` (Bińkowski et al. 2018). Unlike FID it has no bias
    that depends on the sample size, so small samples compare fairly."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    n, m, d = x.shape[0], y.shape[0], x.shape[1]
    if n < 2 or m < 2:
        raise ValueError(f"kid: need at least 2 motions in each set, got {n} and {m}")
    kxx = (x @ x.T / d + 1) ** 3
    kyy = (y @ y.T / d + 1) ** 3
    kxy = (x @ y.T / d + 1) ** 3
    return float((kxx.sum() - np.trace(kxx)) / (n * (n - 1)) + (kyy.sum() - np.trace(kyy)) / (m * (m - 1)) - 2 * kxy.mean())


def match_values(text_emb: np.ndarray, motion_emb: np.ndarray, batches: list[list[int]]) -> dict[str, np.ndarray]:
    """Per pair: the share of its batches in which its motion is among the text's top 1/2/3
    (1.0 or 0.0 with one batch) and its matching distance; NaN for pairs in no batch."""
    n = text_emb.shape[0]
    sums = {k: np.zeros(n) for k in MATCH_KEYS}
    count = np.zeros(n)
    for b in batches:
        dist = M.euclidean_distance_matrix(text_emb[b], motion_emb[b])
        rank = (dist < np.diag(dist)[:, None]).sum(axis=1)  # motions nearer than the true one
        for k in range(3):
            sums[f"r_precision_top{k + 1}"][b] += (rank <= k).astype(np.float64)
        sums["matching_score"][b] += np.diag(dist)
        count[b] += 1
    with np.errstate(invalid="ignore", divide="ignore"):
        return {k: np.where(count > 0, v / count, np.nan) for k, v in sums.items()}


def shuffled_pairs(n: int, keys: list[str], rng: np.random.Generator) -> np.ndarray:
    """A permutation that gives every pair another content's caption (where possible): the
    shuffled-caption sanity row, whose R-precision must sit at chance."""
    perm = rng.permutation(n)
    for _ in range(5):
        same = [i for i in range(n) if keys[perm[i]] == keys[i]]
        if not same:
            break
        for i in same:
            j = int(rng.integers(n))
            perm[i], perm[j] = perm[j], perm[i]
    return perm


#: Distinct-content batches drawn per level and seed, per batch's worth of motions.
BATCH_DRAWS_PER_BATCH = 3


def r_precision_batches(keys: list[str], seed: list[int], size: int) -> list[list[int]]:
    """The R-precision batches of one level and seed: ``3 · ⌈n / size⌉`` draws of distinct
    content (:func:`~ikmo.eval.selection.content_batch_draws`), the same for every row."""
    draws = BATCH_DRAWS_PER_BATCH * max(1, -(-len(keys) // size))
    return content_batch_draws(keys, np.random.default_rng(seed), size, draws)


def distribution(emb: np.ndarray, ref: Reference, diversity_pairs: int, seed: list[int]) -> dict[str, float]:
    return {"fid": ref.fid(emb), "kid": ref.kid(emb),
            "diversity": M.diversity(emb, np.random.default_rng(seed), diversity_pairs)}


# --- intervals and comparisons ---------------------------------------------------------------


def bootstrap_indices(n: int, resamples: int, seed: int) -> np.ndarray:
    """``[resamples, n]`` motion positions drawn with replacement (shared by every row)."""
    return np.random.default_rng([seed, 31337]).integers(0, n, size=(resamples, n))


def half_samples(n: int, resamples: int, seed: int) -> np.ndarray:
    """``[resamples, n // 2]`` positions drawn *without* replacement: the resampling for FID,
    KID and diversity. A bootstrap resample repeats motions, and repeated embeddings bias these
    set statistics (FID and KID upwards); a half-sample has none, and the spread of a statistic
    over half-samples approximates its spread at the full size (var ≈ (n/m)(1 − m/n) · var_n = var_n
    for m = n/2)."""
    rng = np.random.default_rng([seed, 4711])
    return np.stack([rng.permutation(n)[: max(2, n // 2)] for _ in range(resamples)])


def _nanmean(x: np.ndarray, axis) -> np.ndarray:
    """``np.nanmean`` without its warning for an all-NaN slice (a metric that does not apply)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(x, axis=axis)


def per_motion_estimate(values: np.ndarray) -> float:
    """``values [seeds, levels, motions]`` → mean over seeds of the mean over levels of the
    mean over motions (NaNs left out at each stage, as OmniControl leaves out sequences without
    a controlled entry)."""
    return float(_nanmean(_nanmean(_nanmean(values, 2), 1), 0))


def per_motion_replicates(values: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """The estimate of :func:`per_motion_estimate` on each resample of the motions: ``[R]``."""
    out = np.empty(idx.shape[0])
    step = max(1, 4_000_000 // max(1, values.size))
    for a in range(0, idx.shape[0], step):
        v = values[:, :, idx[a : a + step]]  # [S, L, r, n]
        out[a : a + step] = _nanmean(_nanmean(_nanmean(v, 3), 1), 0)
    return out


@dataclass(frozen=True)
class Comparison:
    """``a − b`` for one metric: the estimate, its 95 % bootstrap interval, the two-sided
    bootstrap p-value, the Holm-adjusted one, the margin, and the verdict."""

    metric: str
    a: str
    b: str
    level: str
    difference: float
    lo: float
    hi: float
    p: float
    p_holm: float = math.nan
    margin: float | None = None
    finding: bool = False

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def compare(metric: str, a: str, b: str, level: str, est_a: float, est_b: float, rep_a: np.ndarray, rep_b: np.ndarray,
            spread: bool = False) -> Comparison:
    """Paired comparison from replicates made on the same resamples for both rows.

    The p-value is two-sided from the bootstrap standard error of the difference
    (``z = Δ / sd``): a percentile p cannot fall below ``1 / resamples``, which no difference
    would survive after a Holm correction over a whole report. The interval is the percentile
    interval of the replicate differences, or with ``spread=True`` (half-sample replicates) the
    estimate ± 1.96 of their standard deviation."""
    d = rep_a - rep_b
    d = d[np.isfinite(d)]
    diff = est_a - est_b
    if d.size < 2:
        return Comparison(metric, a, b, level, diff, math.nan, math.nan, math.nan)
    sd = float(d.std(ddof=1))
    p = math.erfc(abs(diff) / sd / math.sqrt(2)) if sd > 0 else (1.0 if diff == 0 else 0.0)
    if spread:
        return Comparison(metric, a, b, level, diff, diff - 1.96 * sd, diff + 1.96 * sd, float(p))
    lo, hi = np.percentile(d, [2.5, 97.5])
    return Comparison(metric, a, b, level, diff, float(lo), float(hi), float(p))


def holm(comparisons: list[Comparison], margins: dict[str, float], alpha: float = 0.05) -> list[Comparison]:
    """Holm's step-down adjustment over every comparison of a report, then the verdict: a
    finding needs the adjusted p below ``alpha`` and a difference larger than the metric's
    margin (the smallest difference the protocol can detect)."""
    from dataclasses import replace

    order = sorted((i for i, c in enumerate(comparisons) if math.isfinite(c.p)), key=lambda i: comparisons[i].p)
    m = len(order)
    adjusted = [math.nan] * len(comparisons)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * comparisons[i].p))
        adjusted[i] = running
    out = []
    for c, p in zip(comparisons, adjusted, strict=True):
        margin = margins.get(c.metric)
        beyond = margin is None or abs(c.difference) > margin
        out.append(replace(c, p_holm=p, margin=margin, finding=bool(math.isfinite(p) and p < alpha and beyond)))
    return out
