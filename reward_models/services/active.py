"""Active query selection: after a run, its ensemble scores a candidate pool and the top pairs jump the queue.

Random pairs first (the project's random_phase_pairs preferences), then pairs the ensemble
disagrees on most (variance of P(A > B) across members), with near-duplicates kept out.
Unvoted open pairs are re-scored too, so what annotators see next follows the newest model.
"""

import logging

import numpy as np
import torch
from django.db import transaction

from annotation.models import Pair, Preference, Project
from annotation.services.pairs import pair_create
from reward_models.models import RewardModelRun
from reward_models.selectors import TRAINING_KINDS, project_segments, segment_arrays, training_preferences

logger = logging.getLogger(__name__)

#: Candidate pairs scored per re-scoring, and new pairs queued from them.
POOL_SIZE = 2000
BATCH_SIZE = 100
#: Priority of an actively selected pair: above every random pair (priority 0).
ACTIVE_PRIORITY_BASE = 1.0


def project_in_random_phase(*, project: Project) -> bool:
    """Whether the project still samples pairs at random (too few preferences, or random strategy)."""
    if project.selection_strategy != Project.Selection.ACTIVE:
        return True
    done = Preference.objects.filter(pair__project=project, pair__kind__in=TRAINING_KINDS).count()
    return done < project.random_phase_pairs


def project_rescore(*, run: RewardModelRun, pool: int = POOL_SIZE, batch: int = BATCH_SIZE, seed: int = 0) -> int:
    """Score a candidate pool with the run's ensemble and queue the top pairs; returns how many were queued.

    Does nothing for projects in their random phase, for unusable runs, and for vision runs
    (their candidates would need frame embeddings of every segment; state models only for now).
    """
    from reward_models.ml.active import disagreement_scores, segment_features, select_queries
    from reward_models.ml.bundle import load_bundle
    from reward_models.services.training import _bundle_dir

    project = run.project
    if run.status != RewardModelRun.Status.SUCCEEDED or run.architecture != RewardModelRun.Architecture.MLP:
        return 0
    if project_in_random_phase(project=project):
        return 0
    segments = list(project_segments(project=project, ready_only=True))
    if len(segments) < 2:
        return 0
    arrays = segment_arrays(segments=segments)
    ids = [s.pk for s in segments]
    index = {sid: i for i, sid in enumerate(ids)}
    obs = torch.as_tensor(np.stack([arrays[s].observations for s in ids]))
    act = torch.as_tensor(np.stack([arrays[s].actions for s in ids]))
    ensemble = load_bundle(_bundle_dir(run)).model
    noise = float(run.hyperparameters.get("noise", 0.1))

    existing = {
        (index[a], index[b])
        for a, b in Pair.objects.filter(project=project).values_list("segment_a_id", "segment_b_id")
        if a in index and b in index
    }
    rng = np.random.default_rng([seed, run.pk])
    cand = rng.integers(0, len(ids), size=(pool, 2))
    cand = cand[cand[:, 0] != cand[:, 1]]
    scores = disagreement_scores(ensemble, (obs, act), cand, noise=noise)
    chosen = select_queries(scores, cand, batch, features=segment_features(obs, act), min_distance=0.5, exclude=existing)

    open_pairs = list(
        Pair.objects.filter(project=project, state=Pair.State.OPEN, kind=Pair.Kind.PRODUCTION, votes=0)
        .values_list("pk", "segment_a_id", "segment_b_id")
    )
    known = [(pk, index[a], index[b]) for pk, a, b in open_pairs if a in index and b in index]
    rescored = {}
    if known:
        known_scores = disagreement_scores(ensemble, (obs, act), np.array([[a, b] for _, a, b in known]), noise=noise)
        rescored = {pk: float(s) for (pk, _, _), s in zip(known, known_scores, strict=True)}
    scale = float(np.nanmax(scores)) if len(scores) and np.isfinite(np.nanmax(scores)) and np.nanmax(scores) > 0 else 1.0
    with transaction.atomic():
        for pk, score in rescored.items():
            Pair.objects.filter(pk=pk, votes=0).update(priority=ACTIVE_PRIORITY_BASE + score / scale)
        made = 0
        segs = {s.pk: s for s in segments}
        for i in chosen:
            a, b = int(cand[i, 0]), int(cand[i, 1])
            pair_create(project=project, segment_a=segs[ids[a]], segment_b=segs[ids[b]],
                        priority=ACTIVE_PRIORITY_BASE + float(scores[i]) / scale)  # fmt: skip
            made += 1
    logger.info("run %s re-scored %s open pairs and queued %s new ones for %s", run.pk, len(rescored), made, project)
    return made


def projects_due_for_retraining() -> list[tuple[Project, RewardModelRun]]:
    """(project, last finished run) of projects with enough new preferences since that run."""
    due = []
    for project in Project.objects.filter(status=Project.Status.ACTIVE, retrain_every__gt=0):
        if RewardModelRun.objects.filter(project=project, status__in=RewardModelRun.ACTIVE_STATUSES).exists():
            continue
        last = RewardModelRun.objects.filter(project=project, status=RewardModelRun.Status.SUCCEEDED).order_by("-finished_at").first()
        if last is None:
            continue
        usable = sum(1 for *_, mu in training_preferences(project=project, label_filter=last.label_filter) if mu is not None)
        if usable - last.n_preferences >= project.retrain_every:
            due.append((project, last))
    return due


def retrain_due_projects() -> int:
    """Start a run like the last one for every project with retrain_every new preferences; returns how many."""
    from annotation.errors import ClipwiseError
    from reward_models.services.training import run_start

    started = 0
    for project, last in projects_due_for_retraining():
        try:
            run_start(
                project=project, architecture=last.architecture, ensemble_size=last.ensemble_size,
                hyperparameters=last.hyperparameters, label_filter=last.label_filter, encoder_mode=last.encoder_mode,
                pretrained_weights=last.pretrained_weights, base_run=last.base_run,
            )  # fmt: skip
            started += 1
        except ClipwiseError as exc:
            logger.info("not retraining %s: %s", project, exc.message)
    return started



