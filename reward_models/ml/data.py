"""Preference datasets: unique segments stored once, pairs as index arrays.

A ``PreferenceData`` holds S unique segments of length L and N labeled pairs:

- ``segments_obs`` (S, L, obs_dim) float32 and ``segments_act`` (S, L, act_dim) float32, or
- ``segments_emb`` (S, L, 512) float32 frame embeddings, or
- ``segments_frames`` (S, L, H, W, 3) uint8 small frames;
- ``idx_a``, ``idx_b`` (N,) int64 indices into the segments; ``mu_a`` (N,) float32 label
  probability that A is preferred (1, 0, 0.5 for equal).

Observations and actions are per step: ``segments_obs[s, t]`` is the observation in which
``segments_act[s, t]`` was taken, so both have L steps (drop the observation after the last
action). Mismatched shapes raise a ValueError that names both arrays and their sizes.

Because every pair refers to segments by index, training computes each unique segment once
per step however many pairs share it. Can't-tell judgements (mu None or NaN) are dropped by
``preference_data_from_pairs`` and counted in ``n_dropped``.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Hashable, Iterable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import torch
from torch import Tensor

SegmentId = Hashable


@dataclass
class PreferenceData:
    """Unique segment tensors plus labeled pairs (see the module docstring for shapes)."""

    idx_a: Tensor
    """(N,) int64 index of each pair's first segment."""
    idx_b: Tensor
    """(N,) int64 index of each pair's second segment."""
    mu_a: Tensor
    """(N,) float32 probability that A is preferred: 1, 0, or 0.5 for equal (never NaN)."""
    segments_obs: Tensor | None = None
    """(S, L, obs_dim) float32 observations, for state models."""
    segments_act: Tensor | None = None
    """(S, L, act_dim) float32 actions, for state models that read actions."""
    segments_emb: Tensor | None = None
    """(S, L, E) float32 precomputed frame embeddings, for frozen-encoder vision models."""
    segments_frames: Tensor | None = None
    """(S, L, H, W, 3) uint8 small frames, for fine-tuned vision models."""
    segment_ids: list[SegmentId] | None = None
    """Optional external id of each of the S segments (e.g. database primary keys)."""
    true_returns: Tensor | None = None
    """(S,) optional true segment returns, for evaluation only."""
    successes: Tensor | None = None
    """(S,) optional 0/1 success flags, for evaluation only."""
    n_dropped: int = 0
    """How many input judgements were dropped as can't-tell / incomparable."""
    meta: dict[str, Any] = field(default_factory=dict)
    """Free-form provenance (project id, label filter...), copied into bundles by callers."""

    def __post_init__(self) -> None:
        self.idx_a = torch.as_tensor(self.idx_a, dtype=torch.int64)
        self.idx_b = torch.as_tensor(self.idx_b, dtype=torch.int64)
        self.mu_a = torch.as_tensor(self.mu_a, dtype=torch.float32)
        n = self.idx_a.shape[0]
        assert self.idx_a.shape == (n,) and self.idx_b.shape == (n,) and self.mu_a.shape == (n,), (
            self.idx_a.shape,
            self.idx_b.shape,
            self.mu_a.shape,
        )
        if torch.isnan(self.mu_a).any():
            raise ValueError("mu_a contains NaN; build with preference_data_from_pairs to drop can't-tell pairs")
        if ((self.mu_a < 0) | (self.mu_a > 1)).any():
            raise ValueError("mu_a must lie in [0, 1]")
        for name in ("segments_obs", "segments_act", "segments_emb", "segments_frames"):
            value = getattr(self, name)
            if value is not None and not isinstance(value, Tensor):
                dtype = torch.uint8 if name == "segments_frames" else torch.float32
                setattr(self, name, torch.as_tensor(np.asarray(value), dtype=dtype))
        if all(t is None for t in self._segment_tensors()):
            raise ValueError("PreferenceData needs segments_obs, segments_emb or segments_frames")
        check_segment_shapes(
            observations=self.segments_obs,
            actions=self.segments_act,
            embeddings=self.segments_emb,
            frames=self.segments_frames,
        )
        s = self.num_segments
        if n and (
            min(int(self.idx_a.min()), int(self.idx_b.min())) < 0
            or max(int(self.idx_a.max()), int(self.idx_b.max())) >= s
        ):
            raise ValueError(f"pair indices out of range for {s} segments")
        if self.segment_ids is not None and len(self.segment_ids) != s:
            raise ValueError(f"{len(self.segment_ids)} segment ids for {s} segments")

    def _segment_tensors(self) -> tuple[Tensor | None, ...]:
        return (self.segments_obs, self.segments_act, self.segments_emb, self.segments_frames)

    @property
    def kind(self) -> str:
        """Model input kind: "state" (obs/actions), "embeddings" or "frames"."""
        if self.segments_obs is not None:
            return "state"
        if self.segments_emb is not None:
            return "embeddings"
        return "frames"

    @property
    def num_pairs(self) -> int:
        """N, the number of labeled pairs."""
        return int(self.idx_a.shape[0])

    @property
    def num_segments(self) -> int:
        """S, the number of unique segments."""
        return int(next(t for t in self._segment_tensors() if t is not None).shape[0])

    @property
    def segment_length(self) -> int:
        """L, steps per segment."""
        return int(next(t for t in self._segment_tensors() if t is not None).shape[1])

    @property
    def obs_dim(self) -> int:
        """Observation size (0 unless kind is "state")."""
        return 0 if self.segments_obs is None else int(self.segments_obs.shape[-1])

    @property
    def act_dim(self) -> int:
        """Action size (0 without actions)."""
        return 0 if self.segments_act is None else int(self.segments_act.shape[-1])

    def segment_inputs(self, index: Tensor | None = None) -> tuple[Tensor, ...]:
        """Model inputs for the selected segments: (obs, act) / (obs,) / (emb,) / (frames,).

        Each tensor is (len(index), L, ...); all S segments when index is None.
        """

        def pick(t: Tensor) -> Tensor:
            return t if index is None else t[index]

        if self.kind == "state":
            assert self.segments_obs is not None
            if self.segments_act is None:
                return (pick(self.segments_obs),)
            return (pick(self.segments_obs), pick(self.segments_act))
        if self.kind == "embeddings":
            assert self.segments_emb is not None
            return (pick(self.segments_emb),)
        assert self.segments_frames is not None
        return (pick(self.segments_frames),)

    def subset(self, pair_index: Any) -> PreferenceData:
        """The same segments (shared, not copied) with only the selected pairs."""
        idx = torch.as_tensor(np.asarray(pair_index), dtype=torch.int64)
        return replace(self, idx_a=self.idx_a[idx], idx_b=self.idx_b[idx], mu_a=self.mu_a[idx], meta=dict(self.meta))

    def to(self, device: torch.device | str) -> PreferenceData:
        """A copy with every tensor on device."""

        def mv(t: Tensor | None) -> Tensor | None:
            return None if t is None else t.to(device)

        return replace(
            self,
            idx_a=self.idx_a.to(device),
            idx_b=self.idx_b.to(device),
            mu_a=self.mu_a.to(device),
            segments_obs=mv(self.segments_obs),
            segments_act=mv(self.segments_act),
            segments_emb=mv(self.segments_emb),
            segments_frames=mv(self.segments_frames),
            true_returns=mv(self.true_returns),
            successes=mv(self.successes),
        )


#: Dimensions after (S, L) of each segment array, for the shape messages.
_TRAILING = {"observations": "obs_dim", "actions": "act_dim", "embeddings": "512", "frames": "H, W, 3"}
_TRIM_HINT = (
    "trim the observations to the steps the actions were taken in (e.g. obs[:, :-1] when the "
    "observation after the last action is included), so that observation t is the one action t was taken in"
)


def check_segment_shapes(
    *, observations: Any = None, actions: Any = None, embeddings: Any = None, frames: Any = None
) -> None:
    """Check that segment arrays are (S, L, ...) and agree on S and L; raise a ValueError saying what is wrong.

    Args:
        observations: (S, L, obs_dim); actions: (S, L, act_dim); embeddings: (S, L, 512);
            frames: (S, L, H, W, 3). Any of them may be None.
    """
    arrays = {"observations": observations, "actions": actions, "embeddings": embeddings, "frames": frames}
    present = {k: tuple(np.shape(v)) for k, v in arrays.items() if v is not None}
    for name, shape in present.items():
        want = 5 if name == "frames" else 3
        if len(shape) != want or (name == "frames" and shape[-1] != 3):
            raise ValueError(
                f"{name} must be (segments, steps, {_TRAILING[name]}), got shape {shape}"
                + (": stack the segments along a first axis" if len(shape) == want - 1 else "")
            )
    names = list(present)
    for other in names[1:]:
        first = names[0]
        (s0, l0), (s1, l1) = present[first][:2], present[other][:2]
        if s0 != s1:
            raise ValueError(f"{first} holds {s0} segments, {other} {s1}: give every array one row per segment")
        if l0 != l1:
            hint = _TRIM_HINT if {first, other} == {"observations", "actions"} else "give them the same steps"
            raise ValueError(f"{first} has {l0} steps per segment, {other} {l1}: {hint}")


def _stack(values: list[Any], dtype: torch.dtype) -> Tensor:
    return torch.as_tensor(np.stack([np.asarray(v) for v in values]), dtype=dtype)


def preference_data_from_pairs(
    pairs: Iterable[tuple[SegmentId, SegmentId, float | None]],
    *,
    obs: Mapping[SegmentId, Any] | None = None,
    actions: Mapping[SegmentId, Any] | None = None,
    embeddings: Mapping[SegmentId, Any] | None = None,
    frames: Mapping[SegmentId, Any] | None = None,
    true_returns: Mapping[SegmentId, float] | None = None,
    successes: Mapping[SegmentId, float] | None = None,
) -> PreferenceData:
    """Build PreferenceData from (seg_a_id, seg_b_id, mu_a) triples and per-segment arrays.

    Triples whose mu_a is None or NaN (can't tell / incomparable) are dropped and counted
    in ``n_dropped``. Only segments used by a kept pair are stored, each once, in order of
    first use; ``segment_ids`` maps rows back to the caller's ids.

    Args:
        pairs: (a_id, b_id, mu_a) with mu_a in [0, 1] (1: A better, 0: B better, 0.5: equal).
        obs: id -> (L, obs_dim) observations; actions: id -> (L, act_dim).
        embeddings: id -> (L, 512) frame embeddings; frames: id -> (L, H, W, 3) uint8.
        true_returns, successes: optional id -> scalar, for evaluation.
    """
    if obs is None and embeddings is None and frames is None:
        raise ValueError("pass obs (and actions), embeddings, or frames for the segments")
    kept: list[tuple[SegmentId, SegmentId, float]] = []
    dropped = 0
    for a, b, mu in pairs:
        mu_f = math.nan if mu is None else float(mu)
        if math.isnan(mu_f):
            dropped += 1
            continue
        if not 0.0 <= mu_f <= 1.0:
            raise ValueError(f"mu_a must be in [0, 1] or None, got {mu!r} for pair ({a!r}, {b!r})")
        kept.append((a, b, mu_f))

    if not kept:
        raise ValueError(f"no usable pairs: all {dropped} judgements were can't tell / incomparable")

    order: dict[SegmentId, int] = {}
    for a, b, _ in kept:
        for s in (a, b):
            if s not in order:
                order[s] = len(order)
    ids = list(order)

    def gather(m: Mapping[SegmentId, Any] | None, dtype: torch.dtype) -> Tensor | None:
        if m is None:
            return None
        missing = [s for s in ids if s not in m]
        if missing:
            raise KeyError(f"no arrays for segments {missing[:5]}")
        return _stack([m[s] for s in ids], dtype)

    _check_each_segment(ids, obs=obs, actions=actions, embeddings=embeddings, frames=frames)
    seg_obs = gather(obs, torch.float32)
    seg_act = gather(actions, torch.float32)
    seg_emb = gather(embeddings, torch.float32)
    seg_frames = gather(frames, torch.uint8)
    return PreferenceData(
        idx_a=torch.tensor([order[a] for a, _, _ in kept], dtype=torch.int64),
        idx_b=torch.tensor([order[b] for _, b, _ in kept], dtype=torch.int64),
        mu_a=torch.tensor([m for _, _, m in kept], dtype=torch.float32),
        segments_obs=seg_obs,
        segments_act=seg_act,
        segments_emb=seg_emb,
        segments_frames=seg_frames,
        segment_ids=ids,
        true_returns=None if true_returns is None else torch.tensor([float(true_returns[s]) for s in ids]),
        successes=None if successes is None else torch.tensor([float(successes[s]) for s in ids]),
        n_dropped=dropped,
    )


def _check_each_segment(ids: list[SegmentId], **arrays: Mapping[SegmentId, Any] | None) -> None:
    """Per segment, the arrays agree on the number of steps, and every segment has the same one."""
    names = {"obs": "observations", "actions": "actions", "embeddings": "embeddings", "frames": "frames"}
    given = {names[k]: m for k, m in arrays.items() if m is not None}
    first_len: tuple[SegmentId, int] | None = None
    for seg in ids:
        lengths = {name: int(np.shape(m[seg])[0]) if np.ndim(m[seg]) else 0 for name, m in given.items() if seg in m}
        if "observations" in lengths and "actions" in lengths and lengths["observations"] != lengths["actions"]:
            raise ValueError(
                f"segment {seg!r}: observations has {lengths['observations']} steps, actions "
                f"{lengths['actions']}: {_TRIM_HINT}"
            )
        for name, n in lengths.items():
            if first_len is None:
                first_len = (seg, n)
            elif n != first_len[1]:
                raise ValueError(
                    f"segment {seg!r} has {n} steps of {name}, segment {first_len[0]!r} {first_len[1]}: "
                    "every segment must have the same number of steps"
                )


def split_pairs(
    n_pairs: int, val_fraction: float, rng: np.random.Generator, candidates: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Seeded random split of pair indices into (train, val); val gets round(n * fraction).

    With val_fraction > 0 and at least 2 pairs, both parts get at least one pair. ``candidates``
    (pair indices) limits the validation pairs to those, and to at most all of them: a model that
    continues another holds out only pairs its start model never saw.
    """
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"val_fraction must be in [0, 1), got {val_fraction}")
    n_val = int(round(n_pairs * val_fraction))
    if val_fraction > 0 and n_pairs >= 2:
        n_val = min(max(n_val, 1), n_pairs - 1)
    if candidates is None:
        perm = rng.permutation(n_pairs)
        return np.sort(perm[n_val:]), np.sort(perm[:n_val])
    candidates = np.unique(np.asarray(candidates, dtype=np.int64))
    if len(candidates) and (candidates[0] < 0 or candidates[-1] >= n_pairs):
        raise ValueError(f"validation candidates must be pair indices below {n_pairs}")
    n_val = min(n_val, len(candidates), max(n_pairs - 1, 0))
    val = np.sort(rng.permutation(candidates)[:n_val])
    return np.setdiff1d(np.arange(n_pairs), val), val


def bootstrap_indices(n: int, k: int, rng: np.random.Generator) -> np.ndarray:
    """(k, n) indices drawn with replacement: one bootstrap resample per ensemble member."""
    return rng.integers(0, n, size=(k, n)) if n else np.zeros((k, 0), dtype=np.int64)


def bootstrap_weights(n: int, k: int, rng: np.random.Generator) -> np.ndarray:
    """(k, n) float32 bootstrap counts: how often each pair appears in each member's resample.

    Weighting every pair's loss by its count is the same objective as training on the
    resample, but lets all members share each minibatch (one forward of the unique segments).
    """
    idx = bootstrap_indices(n, k, rng)
    return np.stack([np.bincount(row, minlength=n) for row in idx]).astype(np.float32).reshape(k, n)


def label_counts(data: PreferenceData) -> dict[str, int]:
    """Counts of labels by kind: a, b, equal, soft (other mu), dropped (can't tell)."""
    mu = data.mu_a
    return {
        "a": int((mu == 1).sum()),
        "b": int((mu == 0).sum()),
        "equal": int((mu == 0.5).sum()),
        "soft": int(((mu != 1) & (mu != 0) & (mu != 0.5)).sum()),
        "dropped": int(data.n_dropped),
    }


def data_hash(data: PreferenceData) -> str:
    """sha256 hex digest of the pairs, labels and segment arrays (identifies a training set)."""
    h = hashlib.sha256()
    tensors: list[tuple[str, Tensor | None]] = [
        ("idx_a", data.idx_a),
        ("idx_b", data.idx_b),
        ("mu_a", data.mu_a),
        ("obs", data.segments_obs),
        ("act", data.segments_act),
        ("emb", data.segments_emb),
        ("frames", data.segments_frames),
    ]
    for name, t in tensors:
        if t is None:
            continue
        arr = t.detach().cpu().contiguous().numpy()
        h.update(f"{name}:{arr.dtype}:{arr.shape};".encode())
        h.update(arr.tobytes())
    return h.hexdigest()
