"""Sampling pairs of ready segments to compare, with the overlap share, honeypots mixed in, and their vote slots."""

from collections.abc import Sequence

import numpy as np
from django.db import IntegrityError, transaction

from annotation.models import Clip, Pair, Project, Segment, Slot


def pair_create(
    *, project: Project, segment_a: Segment, segment_b: Segment, kind: str = Pair.Kind.PRODUCTION, priority: float = 0.0
) -> Pair:
    """Create one pair with the votes its kind needs, and a slot per vote."""
    votes = {
        Pair.Kind.PRODUCTION: project.votes_per_pair,
        Pair.Kind.OVERLAP: project.overlap_votes,
        Pair.Kind.GOLD: 0,
        Pair.Kind.HONEYPOT: project.votes_per_pair,
    }[kind]
    with transaction.atomic():
        pair = Pair.objects.create(
            project=project,
            segment_a=segment_a,
            segment_b=segment_b,
            kind=kind,
            required_votes=votes,
            priority=priority,
        )
        Slot.objects.bulk_create([Slot(pair=pair, number=i) for i in range(votes)])
    return pair


def pairs_sample(
    *,
    project: Project,
    n: int,
    rng: np.random.Generator,
    priority: float = 0.0,
    honeypots: Sequence[tuple[Segment, Segment]] = (),
) -> list[Pair]:
    """Sample n new random pairs of ready segments from different trajectories.

    round(n * overlap_fraction) of them are overlap pairs, which collect the
    project's overlap_votes. Pairs that exist already are not repeated. Each entry of
    ``honeypots`` (segment A, segment B of a gold pair, from qualification, which knows the
    answers) becomes a honeypot pair, spread evenly through the batch so that annotators
    meet them mixed in with the rest (pairs are served in id order among equals).
    """
    segs = list(
        Segment.objects.filter(project=project, clip__status=Clip.Status.READY).values_list("pk", "trajectory_id")
    )
    if len(segs) < 2:
        return []
    ids = np.array([s[0] for s in segs])
    trajs = np.array([s[1] for s in segs])
    existing = {
        tuple(sorted(p))
        for p in Pair.objects.filter(project=project).exclude(kind=Pair.Kind.GOLD).values_list("segment_a", "segment_b")
    }
    chosen: list[tuple[int, int]] = []
    attempts = 0
    while len(chosen) < n and attempts < 20 * n + 100:
        attempts += 1
        i, j = rng.choice(len(ids), size=2, replace=False)
        if trajs[i] == trajs[j] and len(set(trajs)) > 1:
            continue
        key = tuple(sorted((int(ids[i]), int(ids[j]))))
        if key in existing:
            continue
        existing.add(key)
        chosen.append((int(ids[i]), int(ids[j])))
    n_overlap = round(len(chosen) * project.overlap_fraction)
    overlap_idx = set(rng.choice(len(chosen), size=n_overlap, replace=False).tolist()) if n_overlap else set()
    segments = Segment.objects.in_bulk([s for pair in chosen for s in pair])
    plan = [
        (segments[a], segments[b], Pair.Kind.OVERLAP if k in overlap_idx else Pair.Kind.PRODUCTION)
        for k, (a, b) in enumerate(chosen)
    ]
    total = len(plan) + len(honeypots)
    for i, (a, b) in enumerate(honeypots):  # positions (i + 1/2) * total / len(honeypots), in order
        plan.insert(min(len(plan), int((i + 0.5) * total / len(honeypots))), (a, b, Pair.Kind.HONEYPOT))
    created = []
    with transaction.atomic():
        for a, b, kind in plan:
            # A pair another process created since `existing` was read (active selection after a
            # run, a PM's sampling) is skipped, not an error: its savepoint is rolled back alone.
            try:
                created.append(pair_create(project=project, segment_a=a, segment_b=b, kind=kind, priority=priority))
            except IntegrityError as exc:
                if "pair_unique_segments" not in str(exc):
                    raise
    return created
