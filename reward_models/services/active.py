"""Active query selection: after a run, its ensemble scores a candidate pool and the top pairs jump the queue.

Random pairs first (until the project has random_phase_pairs preferences), then pairs the
ensemble disagrees on most (variance of P(A > B) across members), with near-duplicates kept
out. Candidates are drawn among the project's newest segments (``NEWEST_SEGMENTS``: highest
``Trajectory.training_step`` first, then the latest uploads), so in a closed loop the queries
follow the policy as it changes. Unvoted open production pairs on those segments are re-scored
too, and those on older segments drop behind them (priority 0, with the random pairs), so what
annotators see next follows the newest model and the newest policy. Open honeypot and overlap pairs are spread through the new order at the
project's honeypot rate and overlap fraction, so quality control keeps running while
actively selected pairs are served.

torch and reward_models.ml are imported inside the functions that score, so the web process,
which imports the services, never loads torch.
"""

from __future__ import annotations

import logging
from collections import Counter
from typing import TYPE_CHECKING

import numpy as np
from django.db import transaction
from django.db.models import F
from django.utils import timezone

from annotation.labeling.pairs import pair_create
from annotation.media.clips import clip_frames
from annotation.models import Clip, Pair, Project, Segment
from reward_models.models import RewardModelRun
from reward_models.selectors import project_in_random_phase, segment_arrays
from reward_models.services.bundles import bundle_load

if TYPE_CHECKING:
    import torch

    from reward_models.ml.bundle import RewardBundle

#: Re-exported for frontend/runs.py until its import moves to reward_models.selectors (then delete).

logger = logging.getLogger(__name__)

#: Candidate pairs scored per re-scoring, and new pairs queued from them.
POOL_SIZE = 2000
BATCH_SIZE = 100
#: Priority of an actively selected pair: above every random pair (priority 0).
ACTIVE_PRIORITY_BASE = 1.0
#: Distance in standardized segment features (mean and std over time of every observation and
#: action dimension) under which two segments, or two candidate pairs, count as near-duplicates.
MIN_PAIR_DISTANCE = 0.5
#: Segments the candidate pool is drawn from: the project's newest ones (highest training step,
#: then latest upload). 200 segments of 30 steps are the last 6,000 environment steps, about six
#: HalfCheetah episodes: enough pairs for a pool of 2000 (19,900), close enough to the policy now.
NEWEST_SEGMENTS = 200


def newest_segments(*, project: Project, limit: int = NEWEST_SEGMENTS) -> list[Segment]:
    """The project's newest ready segments, up to limit: highest training step first, then the latest upload.

    Trajectories without a training step (rollouts, uploads outside a training loop) count as
    older than any with one, and among themselves the latest upload is the newest.
    """
    qs = (
        Segment.objects.filter(project=project, clip__status=Clip.Status.READY)
        .select_related("trajectory")
        .order_by(F("trajectory__training_step").desc(nulls_last=True), "-trajectory_id", "start")
    )
    return list(qs[:limit])


def project_rescore(
    *, run: RewardModelRun, pool: int = POOL_SIZE, batch: int = BATCH_SIZE, newest: int = NEWEST_SEGMENTS, seed: int = 0
) -> int:
    """Score a candidate pool with the run's ensemble and queue the top pairs; returns how many were queued.

    State models score the segments' observations and actions; vision models (ResNet-18,
    frozen or fine-tuned) score the frames of the segments' rendered clips, one clip at a time.
    Candidates are pairs among the ``newest`` newest segments (``newest_segments``).
    Does nothing for projects in their random phase, for runs that are not the project's
    newest finished run and for single-model runs (no disagreement to rank by). Idempotent:
    a run re-scores the project once (``rescored_at``), in one transaction with the pairs it
    queues.
    """
    project = run.project
    if run.status != RewardModelRun.Status.SUCCEEDED:
        return 0
    if run.ensemble_size < 2:
        logger.info("run %s has one model: no disagreement to select pairs by", run.pk)
        return 0
    if project_in_random_phase(project=project):
        return 0
    with transaction.atomic():
        locked = RewardModelRun.objects.select_for_update().get(pk=run.pk)
        if locked.rescored_at is not None:
            return 0
        newest_run = (
            RewardModelRun.objects.filter(project=project, status=RewardModelRun.Status.SUCCEEDED)
            .order_by("-finished_at", "-pk")
            .values_list("pk", flat=True)
            .first()
        )
        if newest_run != run.pk:
            logger.info("run %s is not the newest model of %s (run %s is): not re-scoring", run.pk, project, newest_run)
            return 0
        made = _rescore(run=locked, project=project, pool=pool, batch=batch, newest=newest, seed=seed)
        locked.rescored_at = timezone.now()
        locked.save(update_fields=["rescored_at"])
    return made


def _rescore(*, run: RewardModelRun, project: Project, pool: int, batch: int, newest: int, seed: int) -> int:
    import torch  # torch: lazy so the web never loads it

    from reward_models.ml.active import (  # torch: lazy, as above
        candidate_pairs,
        disagreement_from_probs,
        member_preference_probs,
        segment_features,
        select_queries,
    )

    segments = newest_segments(project=project, limit=newest)
    if segments:  # candidates must stack: keep the project's usual segment length
        usual = Counter(s.length for s in segments).most_common(1)[0][0]
        segments = [s for s in segments if s.length == usual]
    if len(segments) < 2:
        return 0
    arrays = segment_arrays(segments=segments)
    ids = [s.pk for s in segments]
    index = {sid: i for i, sid in enumerate(ids)}
    obs = torch.as_tensor(np.stack([arrays[s].observations for s in ids]))
    act = torch.as_tensor(np.stack([arrays[s].actions for s in ids]))
    bundle = bundle_load(run)
    returns = _member_returns(bundle, segments=segments, obs=obs, act=act)  # (K, S): each segment once
    noise = float(run.hyperparameters.get("noise", 0.1))

    def disagreement(pairs: np.ndarray) -> np.ndarray:
        return disagreement_from_probs(member_preference_probs(returns, pairs, noise=noise))

    existing = {
        (index[a], index[b])
        for a, b in Pair.objects.filter(project=project).values_list("segment_a_id", "segment_b_id")
        if a in index and b in index
    }
    cand = candidate_pairs(len(ids), pool, rng=np.random.default_rng([seed, run.pk]))
    scores = disagreement(cand)
    # Two clips closer than MIN_PAIR_DISTANCE show the same thing (their comparison says nothing),
    # and two candidates that close to each other would ask the same question twice.
    chosen = select_queries(
        scores, cand, batch, features=segment_features(obs, act), min_distance=MIN_PAIR_DISTANCE,
        duplicate_distance=MIN_PAIR_DISTANCE, exclude=existing,
    )  # fmt: skip

    open_pairs = list(
        Pair.objects.filter(project=project, state=Pair.State.OPEN, kind=Pair.Kind.PRODUCTION, votes=0).values_list(
            "pk", "segment_a_id", "segment_b_id"
        )
    )
    known = [(pk, index[a], index[b]) for pk, a, b in open_pairs if a in index and b in index]
    # Queued for an older policy: behind the new queries, with the random pairs.
    stale = [pk for pk, a, b in open_pairs if (a not in index or b not in index)]
    demoted = Pair.objects.filter(pk__in=stale, votes=0, priority__gt=0).update(priority=0.0)
    rescored: dict[int, float] = {}
    if known:
        known_scores = disagreement(np.array([[a, b] for _, a, b in known]))
        rescored = {pk: float(s) for (pk, _, _), s in zip(known, known_scores, strict=True)}
    top = max(
        [float(x) for x in scores if np.isfinite(x)] + [v for v in rescored.values() if np.isfinite(v)], default=0.0
    )
    scale = top if top > 0 else 1.0

    def priority(score: float) -> float:
        return ACTIVE_PRIORITY_BASE + (score / scale if np.isfinite(score) else 0.0)

    order: list[float] = []  # the priorities of the actively ordered pairs
    for pk, score in rescored.items():
        Pair.objects.filter(pk=pk, votes=0).update(priority=priority(score))
        order.append(priority(score))
    segs = {s.pk: s for s in segments}
    for i in chosen:
        a, b = int(cand[i, 0]), int(cand[i, 1])
        pair_create(
            project=project, segment_a=segs[ids[a]], segment_b=segs[ids[b]], priority=priority(float(scores[i]))
        )
        order.append(priority(float(scores[i])))
    spread = _spread_quality_pairs(project=project, priorities=order)
    logger.info(
        "run %s re-scored %s open pairs (%s on older segments put back), queued %s new ones and spread %s "
        "quality-control pairs through them for %s",
        run.pk, len(rescored), demoted, len(chosen), spread, project,
    )  # fmt: skip
    return len(chosen)


def _member_returns(bundle: RewardBundle, *, segments: list, obs: torch.Tensor, act: torch.Tensor) -> np.ndarray:
    """Each member's predicted return of every segment, (K, S), base model included.

    Vision bundles read each segment's rendered frames: a frozen-encoder bundle embeds them with
    its encoder first. One clip at a time, so memory does not grow with the project.
    """
    import torch  # torch: lazy so the web never loads it

    from reward_models.ml.evaluate import segment_returns  # torch: lazy, as above
    from reward_models.ml.models import precompute_embeddings  # torch: lazy, as above

    kind = bundle.config["input_kind"]
    if kind == "state":
        return segment_returns(bundle.model, (obs, act))
    if kind == "embeddings" and bundle.encoder is None:
        raise ValueError("this vision bundle has no encoder to embed clip frames with")
    clips = {c.segment_id: c for c in Clip.objects.filter(segment__in=segments, status=Clip.Status.READY)}
    columns = []
    for segment in segments:
        frames = torch.as_tensor(clip_frames(clip=clips[segment.pk]))
        x = precompute_embeddings(bundle.encoder, frames) if kind == "embeddings" else frames
        columns.append(segment_returns(bundle.model, (x.unsqueeze(0),), batch_size=1))
    return np.concatenate(columns, axis=1)


def _spread_quality_pairs(*, project: Project, priorities: list[float]) -> int:
    """Give open overlap pairs priorities spread evenly through the active order.

    Without this, active pairs (priority >= 1) would be served before every overlap pair
    (priority 0): agreement would not be measured until the active pairs ran out. Overlap pairs
    take their share of the order (overlap_fraction), at most as many as are open with votes to
    collect. Honeypots need no place in the order: each annotator meets them on their own
    schedule (annotation.labeling.leasing.pair_next_for).
    """
    if not priorities:
        return 0
    ranked = sorted(priorities, reverse=True)
    n = len(ranked)
    spread = 0
    for kind, rate in ((Pair.Kind.OVERLAP, project.overlap_fraction),):
        if rate <= 0:
            continue
        wanted = int(round(n * rate / max(1e-9, 1.0 - rate)))
        open_ids = list(
            Pair.objects.filter(project=project, kind=kind, state=Pair.State.OPEN, remaining__gt=0)
            .order_by("-votes", "pk")  # finish what has started first
            .values_list("pk", flat=True)[:wanted]
        )
        m = len(open_ids)
        for j, pk in enumerate(open_ids):
            position = min(n - 1, int((j + 0.5) * n / m))
            # Just above the active pair at that position (so served right before it).
            above = ranked[position - 1] if position > 0 else ranked[0] + 1e-3
            Pair.objects.filter(pk=pk).update(priority=(ranked[position] + above) / 2)
        spread += m
    return spread
