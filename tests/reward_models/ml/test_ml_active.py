"""Active selection: disagreement ranking and the near-duplicate filter."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from reward_models.ml.active import disagreement_from_probs, disagreement_scores, segment_features, select_queries
from reward_models.ml.models import Ensemble


class _Linear(nn.Module):
    """r(obs) = w . obs, a member with a known opinion."""

    def __init__(self, w: list[float]) -> None:
        super().__init__()
        self.w = nn.Parameter(torch.tensor(w))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return obs @ self.w


def test_pair_the_ensemble_disagrees_on_ranks_first() -> None:
    # members agree that feature 0 is good; they disagree about feature 1
    ens = Ensemble([_Linear([1.0, 1.0]), _Linear([1.0, -1.0])])
    obs = torch.zeros(4, 5, 2)
    obs[0, :, 0] = 1.0  # seg 0: good on feature 0
    obs[2, :, 1] = 1.0  # seg 2: only feature 1
    pairs = np.array([[0, 1], [2, 3]])  # (agreed: 0 > 1), (disputed: 2 vs 3)
    for method in ("variance", "bald"):
        scores = disagreement_scores(ens, (obs,), pairs, method=method)
        assert scores[1] > scores[0] and scores[0] < 1e-9
        assert select_queries(scores, pairs, 1).tolist() == [1]


def test_disagreement_from_probs_values() -> None:
    probs = np.array([[0.9, 0.5, 0.95], [0.1, 0.5, 0.95]])
    var = disagreement_from_probs(probs)
    np.testing.assert_allclose(var, [0.16, 0.0, 0.0])
    bald = disagreement_from_probs(probs, method="bald")
    assert bald[0] > 0.3 and abs(bald[1]) < 1e-9 and abs(bald[2]) < 1e-9


def test_near_duplicate_filter() -> None:
    feats = np.array([[0.0, 0.0], [0.0, 0.0], [5.0, 0.0], [5.0, 0.1], [0.0, 9.0], [9.0, 9.0]])
    # seg 1 is a copy of seg 0; seg 3 is close to seg 2
    pairs = np.array(
        [
            [0, 0],  # same segment
            [0, 1],  # two identical clips
            [0, 2],  # kept
            [2, 0],  # same pair reversed
            [1, 3],  # within min_distance of (0, 2): near-duplicate pair
            [4, 5],  # kept
            [5, 2],  # already labeled (exclude)
            [0, 5],  # kept
        ]
    )
    scores = np.arange(len(pairs), 0, -1, dtype=float)  # earlier = higher score
    chosen = select_queries(scores, pairs, 10, features=feats, min_distance=1.0, exclude=[(2, 5)])
    assert chosen.tolist() == [2, 5, 7]
    # without features only exact repeats and self-pairs are filtered
    assert select_queries(scores, pairs, 10).tolist() == [1, 2, 4, 5, 6, 7]
    assert len(select_queries(scores, pairs, 2, features=feats)) == 2


def test_segment_features_are_standardized_mean_and_std() -> None:
    obs = np.random.default_rng(0).normal(size=(30, 8, 3))
    f = segment_features(obs, obs[..., :2])
    assert f.shape == (30, 10)
    np.testing.assert_allclose(f.mean(axis=0), 0, atol=1e-9)
    np.testing.assert_allclose(f.std(axis=0), 1, atol=1e-9)


def test_candidate_pairs_are_every_pair_when_few_and_a_pool_of_distinct_segments_when_many():
    from reward_models.ml.active import candidate_pairs

    few = candidate_pairs(5, 100, rng=np.random.default_rng(0))
    assert sorted(tuple(sorted(p)) for p in few.tolist()) == [(a, b) for a in range(5) for b in range(a + 1, 5)]
    many = candidate_pairs(200, 500, rng=np.random.default_rng(0))
    assert 450 < len(many) <= 500 and (many[:, 0] != many[:, 1]).all() and many.max() < 200
    assert candidate_pairs(1, 10, rng=np.random.default_rng(0)).shape == (0, 2)
