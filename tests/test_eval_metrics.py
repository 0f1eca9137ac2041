"""The text-to-motion metrics against closed forms and brute-force references."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from ikmo.errors import ShapeError
from ikmo.eval import metrics as M


def _eig_frechet(mu1, s1, mu2, s2) -> float:
    """An independent route: tr((Σ1 Σ2)^½) = Σ √λ(√Σ1 Σ2 √Σ1), via symmetric eigendecompositions."""
    w, v = np.linalg.eigh(s1)
    root = (v * np.sqrt(np.clip(w, 0, None))) @ v.T
    lam = np.linalg.eigvalsh(root @ s2 @ root)
    return float(np.sum((mu1 - mu2) ** 2) + np.trace(s1) + np.trace(s2) - 2 * np.sum(np.sqrt(np.clip(lam, 0, None))))


def test_frechet_distance_of_diagonal_gaussians_has_the_closed_form() -> None:
    rng = np.random.default_rng(0)
    mu1, mu2 = rng.normal(size=8), rng.normal(size=8)
    a, b = rng.uniform(0.1, 2, 8), rng.uniform(0.1, 2, 8)
    expected = np.sum((mu1 - mu2) ** 2) + np.sum((np.sqrt(a) - np.sqrt(b)) ** 2)
    assert M.frechet_distance(mu1, np.diag(a), mu2, np.diag(b)) == pytest.approx(expected, rel=1e-9)


def test_frechet_distance_matches_an_eigendecomposition_reference() -> None:
    rng = np.random.default_rng(1)
    x, y = rng.normal(size=(300, 16)), rng.normal(size=(300, 16)) @ rng.normal(size=(16, 16)) * 0.5 + 0.3
    mu1, s1 = M.activation_statistics(x)
    mu2, s2 = M.activation_statistics(y)
    assert M.frechet_distance(mu1, s1, mu2, s2) == pytest.approx(_eig_frechet(mu1, s1, mu2, s2), rel=1e-6)
    np.testing.assert_allclose(s1, np.cov(x.T), rtol=1e-12)  # N-1 normalisation, rows are samples


def test_fid_of_a_set_against_itself_is_zero_and_grows_with_noise() -> None:
    rng = np.random.default_rng(2)
    emb = rng.normal(size=(400, 32)) @ rng.normal(size=(32, 32))
    ref = M.activation_statistics(emb)
    assert abs(M.fid(emb, ref)) < 1e-6
    values = [M.fid(emb + s * np.random.default_rng(3).normal(size=emb.shape), ref) for s in (0.1, 0.3, 1.0, 3.0)]
    assert all(b > a for a, b in itertools.pairwise(values)), values
    # A rank-deficient covariance (fewer samples than dimensions) still gives a finite number.
    assert math.isfinite(M.fid(emb[:10], ref))


def _r_precision_brute(t: np.ndarray, m: np.ndarray, k: int = 3) -> list[float]:
    n = len(t)
    hits = [0] * k
    for i in range(n):
        d = [float(np.linalg.norm(t[i] - m[j])) for j in range(n)]
        rank = sorted(range(n), key=lambda j: d[j]).index(i)
        for kk in range(k):
            hits[kk] += rank <= kk
    return [h / n for h in hits]


def test_r_precision_and_matching_score_match_brute_force() -> None:
    rng = np.random.default_rng(4)
    t = rng.normal(size=(32, 8))
    m = t + rng.normal(scale=1.0, size=t.shape)
    got = M.r_precision(t, m)
    assert got.r_precision == pytest.approx(_r_precision_brute(t, m))
    assert got.matching_score == pytest.approx(np.mean(np.linalg.norm(t - m, axis=1)))
    assert got.pairs == 32 and got.batch_size == 32


def test_r_precision_of_matched_pairs_is_one_and_of_random_pairs_is_chance() -> None:
    rng = np.random.default_rng(5)
    t = rng.normal(size=(320, 16))
    assert M.r_precision(t, t + 1e-3 * rng.normal(size=t.shape), rng).r_precision == pytest.approx((1.0, 1.0, 1.0))
    random = M.r_precision(t, rng.normal(size=t.shape), rng)
    assert random.chance == pytest.approx((1 / 32, 2 / 32, 3 / 32))
    assert abs(random.r_precision[2] - 3 / 32) < 0.05
    # Batches of 32; an incomplete last batch is dropped (the protocol's drop_last).
    assert M.r_precision(t[:70], t[:70], rng).pairs == 64
    small = M.r_precision(t[:10], t[:10], rng)
    assert (small.pairs, small.batch_size) == (10, 10)


def test_diversity_of_gaussian_embeddings_is_their_expected_pair_distance() -> None:
    rng = np.random.default_rng(6)
    d, sigma = 64, 0.5
    emb = rng.normal(scale=sigma, size=(5000, d))
    # E‖x − y‖ for independent N(0, σ²I) in d dims: σ √2 · √2 Γ((d+1)/2) / Γ(d/2).
    expected = sigma * math.sqrt(2) * math.sqrt(2) * math.exp(math.lgamma((d + 1) / 2) - math.lgamma(d / 2))
    assert M.diversity(emb, rng, 300) == pytest.approx(expected, rel=0.05)
    assert M.diversity(np.ones((20, 4)), rng) == 0.0


def test_multimodality() -> None:
    rng = np.random.default_rng(7)
    same = np.repeat(rng.normal(size=(5, 1, 8)), 10, axis=1)
    assert M.multimodality(same, rng) == 0.0
    spread = same + rng.normal(scale=0.1, size=same.shape)
    assert 0 < M.multimodality(spread, rng) < M.multimodality(same + rng.normal(scale=1.0, size=same.shape), rng)
    with pytest.raises(ShapeError, match="repeats"):
        M.multimodality(rng.normal(size=(5, 8)), rng)


def test_summaries_give_the_fields_interval() -> None:
    s = M.summarize([1.0, 2.0, 3.0, 4.0])
    assert s.mean == 2.5
    assert s.ci95 == pytest.approx(1.96 * np.std([1, 2, 3, 4]) / 2)
    assert math.isnan(M.summarize([5.0]).ci95)
    assert M.summarize([1.0, float("nan"), 3.0]).mean == 2.0
    assert math.isnan(M.summarize([float("nan")]).mean)


def test_bad_embeddings_are_rejected() -> None:
    with pytest.raises(ShapeError, match="pair up"):
        M.r_precision(np.zeros((4, 3)), np.zeros((5, 3)))
    with pytest.raises(ShapeError, match="NaN"):
        M.fid(np.full((4, 3), np.nan), np.zeros((4, 3)))
    with pytest.raises(ShapeError, match=r"\[N, dim\]"):
        M.diversity(np.zeros(5), np.random.default_rng(0))
