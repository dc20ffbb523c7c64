"""The one npz slicer: a stored trajectory's arrays, and each segment's window of them."""

from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np
from django.core.files.storage import default_storage

from annotation.models import Segment
from annotation.sim.rollout import TrajectoryArrays, from_npz


@dataclass(frozen=True)
class SegmentArrays:
    """One segment's per-step arrays: observations (L, obs_dim), actions (L, act_dim), qpos (L, nq),
    qvel (L, nv), and rewards (L,) and successes (L,) where the upload had them (else None)."""

    observations: np.ndarray
    actions: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    rewards: np.ndarray | None
    successes: np.ndarray | None

    def as_dict(self) -> dict[str, np.ndarray]:
        """The arrays by name, without the missing ones (the export layout)."""
        out = {"observations": self.observations, "actions": self.actions, "qpos": self.qpos, "qvel": self.qvel}
        for key in ("rewards", "successes"):
            value = getattr(self, key)
            if value is not None:
                out[key] = value
        return out


def trajectory_arrays_load(name: str) -> TrajectoryArrays:
    """Read a stored trajectory file (by its storage name) through the storage API."""
    with default_storage.open(name, "rb") as fh:
        return from_npz(fh)


def segment_window(arrays: TrajectoryArrays, *, start: int, length: int) -> SegmentArrays:
    """The window [start, start + length) of a trajectory's arrays."""
    w = slice(start, start + length)
    return SegmentArrays(
        observations=arrays.observations[w],
        actions=arrays.actions[w],
        qpos=arrays.qpos[w],
        qvel=arrays.qvel[w],
        rewards=None if arrays.rewards is None else arrays.rewards[w],
        successes=None if arrays.successes is None else arrays.successes[w],
    )


def segments_with_arrays(segments: Iterable[Segment]) -> Iterator[tuple[Segment, SegmentArrays]]:
    """Each segment (with its trajectory loaded) and its arrays, in the given order.

    A trajectory file is read again only when the trajectory changes, so segments ordered by
    trajectory read every file once and memory holds one trajectory at a time.
    """
    current_id, arrays = None, None
    for segment in segments:
        if segment.trajectory_id != current_id:
            arrays = trajectory_arrays_load(segment.trajectory.data.name)
            current_id = segment.trajectory_id
        yield segment, segment_window(arrays, start=segment.start, length=segment.length)
