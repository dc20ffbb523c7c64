"""Active query selection: rank candidate pairs by ensemble disagreement, keep out near-duplicates.

Christiano et al. 2017 sample many candidate pairs and ask about those where the ensemble
members' predictions vary most. ``disagreement_scores`` computes each candidate segment's
return once per member and scores every pair by the variance of P(A > B) across members
(or by BALD mutual information). ``select_queries`` then takes the top k greedily, skipping
pairs that would waste an annotator's time: a segment against itself or a near-identical
copy, a pair already chosen or already labeled (in either order), or a pair too close in
feature space to one already chosen.

Example::

    feats = segment_features(obs)                                   # (S, F)
    scores = disagreement_scores(ensemble, (obs, act), pairs)       # (N,)
    chosen = select_queries(scores, pairs, 50, features=feats, min_distance=0.5)
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable
from typing import Literal

import numpy as np
import torch
from torch import Tensor, nn

from reward_models.ml.evaluate import segment_returns
from reward_models.ml.loss import preference_probability

DisagreementMethod = Literal["variance", "bald"]


def member_preference_probs(member_returns: np.ndarray, pairs: np.ndarray, *, noise: float = 0.1) -> np.ndarray:
    """(K, N) per-member P(A > B) for (N, 2) pairs of indices into (K, S) member returns."""
    r = torch.as_tensor(np.asarray(member_returns, dtype=np.float32))
    p = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    assert r.dim() == 2, f"member_returns must be (K, S), got {tuple(r.shape)}"
    return preference_probability(r[:, p[:, 0]], r[:, p[:, 1]], noise=noise).numpy()


def _bernoulli_entropy(p: np.ndarray) -> np.ndarray:
    q = np.clip(p, 1e-12, 1 - 1e-12)
    return -(q * np.log(q) + (1 - q) * np.log(1 - q))


def disagreement_from_probs(probs: np.ndarray, *, method: DisagreementMethod = "variance") -> np.ndarray:
    """(N,) disagreement of (K, N) member probabilities.

    "variance": variance of P(A > B) across members (the paper's heuristic).
    "bald": mutual information H(mean p) - mean H(p_k) (Houlsby et al. 2011).
    """
    p = np.asarray(probs, dtype=np.float64)
    assert p.ndim == 2, p.shape
    if method == "variance":
        return p.var(axis=0)
    if method == "bald":
        return _bernoulli_entropy(p.mean(axis=0)) - _bernoulli_entropy(p).mean(axis=0)
    raise ValueError(f"unknown disagreement method {method!r}")


def disagreement_scores(
    ensemble: nn.Module,
    segment_inputs: tuple[Tensor, ...],
    pairs: np.ndarray,
    *,
    noise: float = 0.1,
    method: DisagreementMethod = "variance",
    batch_size: int = 256,
) -> np.ndarray:
    """Disagreement of an Ensemble on candidate pairs (higher: more worth asking).

    Args:
        ensemble: a trained Ensemble (K >= 2 for a meaningful score).
        segment_inputs: candidate segments, e.g. (obs (S, L, obs_dim), act (S, L, act_dim)).
        pairs: (N, 2) indices into those segments.
        noise, method: see member_preference_probs / disagreement_from_probs.
        batch_size: segments per forward pass (each segment is computed once).

    Returns:
        (N,) float64 scores.
    """
    returns = segment_returns(ensemble, segment_inputs, batch_size=batch_size)
    return disagreement_from_probs(member_preference_probs(returns, pairs, noise=noise), method=method)


def segment_features(
    obs: Tensor | np.ndarray, actions: Tensor | np.ndarray | None = None, *, standardize: bool = True
) -> np.ndarray:
    """Cheap per-segment features for near-duplicate checks: mean and std over time.

    Args:
        obs: (S, L, obs_dim) (or embeddings (S, L, E)); actions: optional (S, L, act_dim).
        standardize: z-score each feature over the S segments so distances are in std units.

    Returns:
        (S, F) float64 with F = 2 * (obs_dim [+ act_dim]).
    """
    parts = [np.asarray(obs, dtype=np.float64)]
    if actions is not None:
        parts.append(np.asarray(actions, dtype=np.float64))
    x = np.concatenate(parts, axis=-1)
    assert x.ndim == 3, f"want (S, L, D), got {x.shape}"
    f = np.concatenate([x.mean(axis=1), x.std(axis=1)], axis=-1)
    if standardize and f.shape[0] > 1:
        std = f.std(axis=0)
        f = (f - f.mean(axis=0)) / np.where(std > 0, std, 1.0)
    return f


def candidate_pairs(n: int, pool: int, *, rng: np.random.Generator) -> np.ndarray:
    """(N, 2) candidate pairs of indices into n segments, never a segment against itself.

    Every pair (random A/B sides) when there are at most ``pool`` of them, else ``pool`` pairs
    drawn uniformly (those of a segment with itself dropped, so a few fewer).
    """
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    if n * (n - 1) // 2 <= pool:  # small: every pair is a candidate
        cand = np.array(list(itertools.combinations(range(n), 2)), dtype=np.int64)
        return np.where(rng.random((len(cand), 1)) < 0.5, cand, cand[:, ::-1])
    cand = rng.integers(0, n, size=(pool, 2))
    return cand[cand[:, 0] != cand[:, 1]].astype(np.int64)


def select_queries(
    scores: np.ndarray,
    pairs: np.ndarray,
    k: int,
    *,
    features: np.ndarray | None = None,
    min_distance: float = 0.0,
    duplicate_distance: float = 1e-6,
    exclude: Iterable[tuple[int, int]] | None = None,
) -> np.ndarray:
    """Greedily pick up to k pairs by descending score, skipping near-duplicates.

    A candidate (a, b) is skipped when
      1. a == b, or (with features) ||f_a - f_b|| <= duplicate_distance: the two clips are
         (nearly) the same, so the answer says nothing;
      2. {a, b} equals an already selected pair or one in ``exclude`` (in either order);
      3. (with features and min_distance > 0) its distance to an already selected pair is
         below min_distance, where d((a,b),(c,d)) = min(|fa-fc|+|fb-fd|, |fa-fd|+|fb-fc|) / 2.

    Args:
        scores: (N,) higher is better; NaN counts as lowest.
        pairs: (N, 2) segment indices.
        k: how many to select.
        features: optional (S, F) segment features (e.g. segment_features()).
        min_distance: minimum pair distance between selected pairs (feature units).
        duplicate_distance: segments closer than this count as the same clip.
        exclude: pairs already labeled or queued, as (a, b) index tuples.

    Returns:
        (<= k,) int64 indices into pairs, in selection order.
    """
    s = np.asarray(scores, dtype=np.float64).ravel()
    p = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    assert s.shape[0] == p.shape[0], (s.shape, p.shape)
    f = None if features is None else np.asarray(features, dtype=np.float64)
    if f is not None:
        assert f.ndim == 2 and f.shape[0] > int(p.max(initial=-1)), (
            f"features must be (S, F) covering the pairs, got {f.shape}"
        )
    order = np.argsort(np.where(np.isnan(s), -np.inf, -s), kind="stable")
    seen = {frozenset((int(a), int(b))) for a, b in (exclude or [])}
    chosen: list[int] = []
    chosen_a: list[np.ndarray] = []
    chosen_b: list[np.ndarray] = []
    for i in order:
        if len(chosen) >= k:
            break
        a, b = int(p[i, 0]), int(p[i, 1])
        if a == b:
            continue
        key = frozenset((a, b))
        if key in seen:
            continue
        if f is not None:
            fa, fb = f[a], f[b]
            if np.linalg.norm(fa - fb) <= duplicate_distance:
                continue
            if min_distance > 0 and chosen_a:
                ca, cb = np.stack(chosen_a), np.stack(chosen_b)
                same = np.linalg.norm(ca - fa, axis=1) + np.linalg.norm(cb - fb, axis=1)
                swapped = np.linalg.norm(ca - fb, axis=1) + np.linalg.norm(cb - fa, axis=1)
                if (np.minimum(same, swapped) / 2).min() < min_distance:
                    continue
            chosen_a.append(fa)
            chosen_b.append(fb)
        seen.add(key)
        chosen.append(int(i))
    return np.asarray(chosen, dtype=np.int64)
