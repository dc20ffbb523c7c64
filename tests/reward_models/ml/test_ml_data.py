"""PreferenceData: building from judgements (can't-tell dropped), split, bootstrap, hashing."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from reward_models.ml.data import (
    PreferenceData,
    bootstrap_weights,
    data_hash,
    label_counts,
    preference_data_from_pairs,
    split_pairs,
)


def _segments(ids: list[str]) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    rng = np.random.default_rng(0)
    obs = {i: rng.normal(size=(5, 3)).astype(np.float32) for i in ids}
    act = {i: rng.normal(size=(5, 2)).astype(np.float32) for i in ids}
    return obs, act


def test_builder_drops_cant_tell_and_keeps_ties() -> None:
    obs, act = _segments(["s1", "s2", "s3", "s4", "unused"])
    judgements = [
        ("s1", "s2", 1.0),
        ("s2", "s3", None),  # can't tell
        ("s3", "s1", 0.5),  # equal
        ("s4", "s2", float("nan")),  # incomparable
        ("s1", "s3", 0.0),
    ]
    data = preference_data_from_pairs(judgements, obs=obs, actions=act)
    assert data.num_pairs == 3
    assert data.n_dropped == 2
    assert data.mu_a.tolist() == [1.0, 0.5, 0.0]
    # only segments used by kept pairs are stored, once each, in order of first use
    assert data.segment_ids == ["s1", "s2", "s3"]
    assert data.segments_obs.shape == (3, 5, 3) and data.segments_act.shape == (3, 5, 2)
    assert data.idx_a.tolist() == [0, 2, 0] and data.idx_b.tolist() == [1, 0, 2]
    assert torch.equal(data.segments_obs[2], torch.as_tensor(obs["s3"]))
    assert label_counts(data) == {"a": 1, "b": 1, "equal": 1, "soft": 0, "dropped": 2}


def test_builder_rejects_only_cant_tell_and_bad_labels() -> None:
    obs, _ = _segments(["a", "b"])
    with pytest.raises(ValueError, match="no usable pairs"):
        preference_data_from_pairs([("a", "b", None)], obs=obs)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        preference_data_from_pairs([("a", "b", 2.0)], obs=obs)
    with pytest.raises(KeyError):
        preference_data_from_pairs([("a", "zzz", 1.0)], obs=obs)


def test_container_rejects_nan_labels() -> None:
    with pytest.raises(ValueError, match="NaN"):
        PreferenceData(idx_a=[0], idx_b=[1], mu_a=[float("nan")], segments_obs=torch.zeros(2, 3, 1))


def test_split_is_seeded_disjoint_and_twenty_percent() -> None:
    tr, va = split_pairs(100, 0.2, np.random.default_rng(7))
    tr2, va2 = split_pairs(100, 0.2, np.random.default_rng(7))
    assert len(va) == 20 and len(tr) == 80
    assert not set(tr) & set(va) and set(tr) | set(va) == set(range(100))
    assert np.array_equal(va, va2) and np.array_equal(tr, tr2)
    assert not np.array_equal(va, split_pairs(100, 0.2, np.random.default_rng(8))[1])


def test_split_holds_out_only_the_candidates_and_at_most_all_of_them() -> None:
    new = np.arange(70, 100)  # the pairs a start model never saw
    tr, va = split_pairs(100, 0.2, np.random.default_rng(7), candidates=new)
    assert len(va) == 20 and set(va) <= set(new)
    assert not set(tr) & set(va) and set(tr) | set(va) == set(range(100))
    tr, va = split_pairs(100, 0.2, np.random.default_rng(7), candidates=np.arange(90, 100))
    assert list(va) == list(range(90, 100)) and len(tr) == 90  # fewer candidates than asked: all of them
    with pytest.raises(ValueError, match="below 100"):
        split_pairs(100, 0.2, np.random.default_rng(7), candidates=np.array([5, 100]))


def test_bootstrap_weights_are_resample_counts_per_member() -> None:
    w = bootstrap_weights(50, 3, np.random.default_rng(0))
    assert w.shape == (3, 50)
    assert (w.sum(axis=1) == 50).all()
    assert (w == np.round(w)).all() and (w >= 0).all()
    assert not np.array_equal(w[0], w[1])
    assert np.array_equal(w, bootstrap_weights(50, 3, np.random.default_rng(0)))


def test_subset_shares_segments_and_hash_tracks_labels(make_linear_data) -> None:
    data = make_linear_data(n_pairs=40, n_segments=20)
    sub = data.subset(np.arange(10))
    assert sub.num_pairs == 10 and sub.segments_obs is data.segments_obs
    h = data_hash(data)
    assert h == data_hash(data.subset(np.arange(data.num_pairs)))
    flipped = data.subset(np.arange(data.num_pairs))
    flipped.mu_a = 1.0 - flipped.mu_a
    assert data_hash(flipped) != h


def test_builder_names_the_segment_whose_observations_and_actions_differ_in_length() -> None:
    obs, act = _segments(["s1", "s2"])
    obs["s2"] = np.concatenate([obs["s2"], obs["s2"][-1:]])  # 6 observations for 5 actions
    with pytest.raises(ValueError, match=r"segment 's2': observations has 6 steps, actions 5: trim the observations"):
        preference_data_from_pairs([("s1", "s2", 1.0)], obs=obs, actions=act)
    obs, act = _segments(["s1", "s2"])
    obs["s2"], act["s2"] = obs["s2"][:4], act["s2"][:4]
    with pytest.raises(ValueError, match=r"segment 's2' has 4 steps of observations, segment 's1' 5"):
        preference_data_from_pairs([("s1", "s2", 1.0)], obs=obs, actions=act)


def test_numpy_segment_arrays_become_float32_tensors() -> None:
    obs, act = _segments(["a", "b"])
    data = PreferenceData(
        idx_a=[0], idx_b=[1], mu_a=[1.0], segments_obs=np.stack([obs["a"], obs["b"]]).astype(np.float64),
        segments_act=np.stack([act["a"], act["b"]]),
    )  # fmt: skip
    assert data.segments_obs.dtype == torch.float32 and data.segments_act.shape == (2, 5, 2)
