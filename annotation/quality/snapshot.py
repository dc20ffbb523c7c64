"""The stored quality snapshot of a project: refreshed in the worker after votes, read by the dashboard."""

import io
import logging
import time
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import timedelta

import numpy as np
from django.core.cache import cache
from django.db.models import F, Value
from django.db.models.fields.json import KeyTextTransform
from django.db.models.functions import Coalesce
from django.utils import timezone

from annotation.core.jobs import enqueue_now
from annotation.crowd import N_VALUES
from annotation.labeling.aggregation import preferences_apply_majority, preferences_store_dawid_skene
from annotation.models import AggregationMethod, Judgement, Project, QualitySnapshot
from annotation.quality.answers import with_outcomes, work_answers
from annotation.quality.figures import (
    SNAPSHOT_VERSION,
    CrowdStart,
    crowd_answers,
    crowd_fit,
    project_judgement_count,
    project_quality_compute,
)
from config.celery import TASK_PROJECT_QUALITY_REFRESH

log = logging.getLogger(__name__)

#: Seconds between a pair's aggregation and the refresh it queues (one per project in that time).
QUALITY_REFRESH_DELAY_S = 20
#: Seconds between two refreshes asked to start at once (by pages, or the PM's button), one per project.
QUALITY_REFRESH_NOW_S = 5
#: A page that shows an out-of-date snapshot older than this queues its refresh to start at once.
QUALITY_STALE_OK_S = 120


def quality_snapshot_refresh(*, project: Project, force: bool = False) -> QualitySnapshot:
    """Recompute and store the project's quality figures unless the stored ones are current.

    For a Dawid-Skene project the preferences are refitted first, so the figures describe them;
    for a majority-vote project whose last snapshot was under Dawid-Skene they are put back to
    their majority outcomes. A PM's switch of the method is applied here, in the quality worker
    (project_quality_settings_update queues it): a snapshot of the other method is not current.
    """
    count = project_judgement_count(project=project)
    current = QualitySnapshot.objects.filter(project=project).first()
    if current is not None and _is_current(current, count, project) and not force:
        return current
    started = time.perf_counter()
    if project.aggregation_method == AggregationMethod.MAJORITY and (
        current is None or snapshot_aggregation(current) != AggregationMethod.MAJORITY
    ):
        preferences_apply_majority(project=project)  # switched back from Dawid-Skene (or never refreshed)
    answers, fit = work_answers(project=project), None
    # One Dawid-Skene fit, started from the last refresh's (a warm start: a few rounds instead of ~30),
    # for the figures' comparison of the methods and, in a Dawid-Skene project, for the preferences,
    # which the figures then see with the outcomes it stored.
    subset = crowd_answers(answers)
    if len(subset.labels):
        fit = crowd_fit(subset, start=_crowd_start_load(project.pk))
        _crowd_start_save(project.pk, CrowdStart.of(subset, fit))
        if project.aggregation_method == AggregationMethod.DAWID_SKENE:
            preferences_store_dawid_skene(project=project, pair_ids=answers.pair_ids[subset.pairs], labels=fit.labels)
            answers = with_outcomes(answers, pairs=subset.pairs, labels=fit.labels)
    data = {
        **project_quality_compute(project=project, answers=answers, fit=fit),
        "aggregation_method": project.aggregation_method,
    }
    last_id = Judgement.objects.filter(pair__project=project).order_by("-id").values_list("id", flat=True).first()
    snapshot, _ = QualitySnapshot.objects.update_or_create(
        project=project,
        defaults={
            "judgement_count": count,
            "last_judgement_id": last_id,
            "data": data,
            "compute_ms": round((time.perf_counter() - started) * 1000),
            "computed_at": timezone.now(),
        },
    )
    return snapshot


#: How long a Dawid-Skene fit is kept as the next refresh's start (a warm start only saves time).
CROWD_START_TTL_S = 30 * 24 * 3600


def _crowd_start_key(project_id: int) -> str:
    return f"quality:crowd-start:{project_id}"


def _crowd_start_load(project_id: int) -> CrowdStart | None:
    """The project's last Dawid-Skene fit from the cache, or None (first fit, evicted, or no cache: a cold start)."""
    try:
        blob = cache.get(_crowd_start_key(project_id))
        if blob is None:
            return None
        with np.load(io.BytesIO(blob)) as arrays:
            start = CrowdStart(arrays["annotator_ids"], arrays["confusion"], arrays["priors"])
    except Exception:  # noqa: BLE001 - an unreadable or unreachable start costs only time
        log.warning("No Dawid-Skene start for project %s; fitting from the vote shares", project_id, exc_info=True)
        return None
    k = start.priors.shape[0]
    if k != N_VALUES or start.confusion.shape != (len(start.annotator_ids), k, k):
        return None  # another layout (a release that counts the values otherwise): start cold
    return start


def _crowd_start_save(project_id: int, start: CrowdStart) -> None:
    buffer = io.BytesIO()
    np.savez(buffer, annotator_ids=start.annotator_ids, confusion=start.confusion, priors=start.priors)
    try:
        cache.set(_crowd_start_key(project_id), buffer.getvalue(), timeout=CROWD_START_TTL_S)
    except Exception:  # noqa: BLE001 - the next refresh starts cold
        log.warning("Could not keep the Dawid-Skene start of project %s", project_id, exc_info=True)


def quality_snapshot_for_page(*, project: Project) -> tuple[QualitySnapshot | None, int]:
    """The stored snapshot a page should show (None before the first one), and the project's judgement count now.

    Never computes: at a million pairs a refresh takes minutes of CPU, which no request can
    wait for. When the stored snapshot is out of date, or missing, or stored in an older layout
    (SNAPSHOT_VERSION; the page cannot read it), a refresh is queued on the quality queue and the
    page shows the stored one with its age, or says that the first figures are being computed.
    """
    count = project_judgement_count(project=project)
    snapshot = QualitySnapshot.objects.filter(project=project).first()
    if snapshot is not None and snapshot.data.get("version") != SNAPSHOT_VERSION:
        snapshot = None
    if snapshot is None or snapshot_aggregation(snapshot) != project.aggregation_method:
        quality_refresh_soon(project_id=project.pk, countdown=0)  # none yet, or the PM switched the method
    elif snapshot.judgement_count != count:
        stale = timezone.now() - snapshot.computed_at > timedelta(seconds=QUALITY_STALE_OK_S)
        quality_refresh_soon(project_id=project.pk, countdown=0 if stale else QUALITY_REFRESH_DELAY_S)
    return snapshot, count


def quality_switches_apply() -> list[int]:
    """Queue the refresh of every project whose preferences are not yet in its aggregation method (beat, each minute).

    A PM's switch queues that refresh at once, and the dashboard queues it again when it shows a
    snapshot of the other method. When the broker was unreachable at both, a finished project
    nobody opens would keep its old outcomes, and exports and a retrain started by beat would
    read them: this sweep closes that gap. A project without a snapshot has majority outcomes.
    Returns the projects' ids (their refreshes are debounced as quality_refresh_soon's are).
    """
    stored = Coalesce(
        KeyTextTransform("aggregation_method", "quality_snapshot__data"), Value(AggregationMethod.MAJORITY.value)
    )
    pending = list(
        Project.objects.annotate(stored_method=stored)
        .exclude(aggregation_method=F("stored_method"))
        .order_by("pk")
        .values_list("pk", flat=True)
    )
    for project_id in pending:
        quality_refresh_soon(project_id=project_id, countdown=0)
    return pending


def snapshot_aggregation(snapshot: QualitySnapshot) -> str:
    """The aggregation method the snapshot's refresh put the preferences in (snapshots before the key: majority)."""
    return snapshot.data.get("aggregation_method", AggregationMethod.MAJORITY)


def _is_current(snapshot: QualitySnapshot, count: int, project: Project) -> bool:
    """Whether the snapshot holds every judgement, in the layout this code reads, under the project's method."""
    return (
        snapshot.judgement_count == count
        and snapshot.data.get("version") == SNAPSHOT_VERSION
        and snapshot_aggregation(snapshot) == project.aggregation_method
    )


#: Per process: when this process last saw a refresh queued for a project (monotonic seconds).
_refresh_seen: dict[int, float] = {}


def quality_refresh_soon(*, project_id: int, countdown: float = QUALITY_REFRESH_DELAY_S) -> bool:
    """Queue a refresh of the project's figures in countdown seconds, unless one is queued already.

    Called after commit, and by pages whose figures are out of date (countdown 0 when there are
    none yet or they are older than QUALITY_STALE_OK_S). A broker that cannot be reached is
    logged, never raised: the votes are stored, and the page shows the last figures with their
    age. A process that queued or saw a queued refresh for the project in the last
    QUALITY_REFRESH_DELAY_S does not even ask Redis again (the hot path aggregates a pair every
    third vote).
    """
    now = time.monotonic()
    # A refresh asked to start at once does not wait behind one queued for later (by a vote, up to
    # QUALITY_REFRESH_DELAY_S away): it has its own, shorter debounce.
    key, seen = (
        (f"quality-refresh:{project_id}", project_id)
        if countdown
        else (f"quality-refresh-now:{project_id}", -project_id)
    )
    window = QUALITY_REFRESH_DELAY_S if countdown else QUALITY_REFRESH_NOW_S
    if now - _refresh_seen.get(seen, -1e9) < window:
        return False
    try:
        queued = cache.add(key, 1, timeout=window)
        _refresh_seen[seen] = now
        if not queued:
            return False
        enqueue_now(TASK_PROJECT_QUALITY_REFRESH, project_id, countdown=countdown)
    except Exception:  # noqa: BLE001 - the judgement is stored; the figures can wait
        log.exception("Could not queue a quality refresh of project %s", project_id)
        return False
    return True


def pair_aggregated_receiver(sender, *, project_id: int, **kwargs) -> None:
    """Receiver of annotation.core.signals.pair_aggregated: the project's figures are out of date."""
    quality_refresh_soon(project_id=project_id)


@contextmanager
def quality_refresh_running(*, project_id: int, lease_s: float) -> Iterator[bool]:
    """Hold the project's refresh lock while the block runs; yields False when another holder has it.

    The lock is a cache key with a timeout (lease_s, the task's hard limit), so a worker that
    died holding it frees it by itself. A cache that cannot be reached yields True (run anyway):
    two refreshes at once waste work but store the same figures.
    """
    key = f"quality-refresh-running:{project_id}"
    try:
        alone = cache.add(key, 1, timeout=lease_s)
    except Exception:  # noqa: BLE001 - no cache: run without the lock
        log.warning("No cache for the quality refresh lock of project %s; refreshing without it", project_id)
        yield True
        return
    try:
        yield alone
    finally:
        if alone:
            try:
                cache.delete(key)
            except Exception:  # noqa: BLE001 - the timeout frees it
                log.warning("Could not free the quality refresh lock of project %s", project_id)


def quality_refresh_waiting(*, project_id: int, claim: bool, lease_s: float) -> bool:
    """Claim (claim=True) or give up the project's one waiting refresh turn; True when claimed.

    A cache key with a timeout (lease_s), like the running lock: a waiting message lost with its
    worker frees the turn by itself. A cache that cannot be reached grants the turn (a refresh
    too many wastes work; one too few leaves the figures behind).
    """
    key = f"quality-refresh-waiting:{project_id}"
    try:
        if claim:
            return bool(cache.add(key, 1, timeout=lease_s))
        cache.delete(key)
    except Exception:  # noqa: BLE001 - no cache: wait anyway
        log.warning("No cache for the quality refresh turn of project %s", project_id)
        return claim
    return False
