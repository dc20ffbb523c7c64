"""The stored quality figures: computed once per set of judgements, refreshed after votes, settings a PM can change."""

import uuid
from datetime import timedelta
from decimal import Decimal

import pytest
from django.core.cache import cache
from django.utils import timezone

from annotation import tasks
from annotation.access.roles import ANNOTATOR
from annotation.core.errors import ClipwiseError
from annotation.labeling.judging import judgement_submit
from annotation.labeling.leasing import pair_next_for
from annotation.labeling.pairs import pair_create
from annotation.models import AggregationMethod, QualitySnapshot
from annotation.quality import snapshot as quality_service
from annotation.quality.figures import SNAPSHOT_VERSION
from annotation.quality.project_settings import project_quality_settings_update
from annotation.quality.snapshot import (
    QUALITY_STALE_OK_S,
    quality_refresh_soon,
    quality_snapshot_for_page,
    quality_snapshot_refresh,
)
from config.celery import TASK_PROJECT_QUALITY_REFRESH
from config.celery import app as celery_app

from factories import make_project, make_qualified, make_ready_segments, make_user

pytestmark = pytest.mark.django_db


@pytest.fixture
def computes(monkeypatch):
    """Count the full computations."""
    calls = []
    real = quality_service.project_quality_compute
    monkeypatch.setattr(quality_service, "project_quality_compute", lambda **kw: calls.append(1) or real(**kw))
    return calls


def _vote(project, pair, n):
    for _ in range(n):
        user = make_user(f"s{uuid.uuid4().hex[:8]}", role=ANNOTATOR)
        make_qualified(user, project)
        lease = pair_next_for(annotator=user, project=project)
        judgement_submit(
            annotator=user, assignment_token=lease.token, choice="left", client_id=uuid.uuid4(), decision_ms=900
        )


@pytest.fixture
def project_with_votes():
    project = make_project()
    segs = make_ready_segments(project, 4)
    pair = pair_create(project=project, segment_a=segs[0], segment_b=segs[1])
    _vote(project, pair, 2)
    return project, segs


@pytest.fixture
def sent(monkeypatch, project_with_votes):
    """The tasks published (name, args, countdown), with the project's refresh debounce cleared first."""
    published = []
    monkeypatch.setattr(
        celery_app, "send_task", lambda name, **kw: published.append((name, kw["args"], kw["countdown"]))
    )
    monkeypatch.setattr(quality_service, "_refresh_seen", {})
    _debounce_over(project_with_votes[0])
    return published


def _debounce_over(project) -> None:
    """As in another process, or once QUALITY_REFRESH_DELAY_S has passed: the next ask queues a refresh."""
    for seen in (project.pk, -project.pk):
        quality_service._refresh_seen.pop(seen, None)
    cache.delete_many([f"quality-refresh{k}:{project.pk}" for k in ("", "-now", "-waiting")])


def test_the_page_never_computes_and_queues_the_first_snapshot_at_once(project_with_votes, computes, sent):
    project, _ = project_with_votes
    snapshot, count = quality_snapshot_for_page(project=project)
    assert (snapshot, count, computes) == (None, 2, [])  # the page says the figures are being computed
    assert sent == [(TASK_PROJECT_QUALITY_REFRESH, (project.pk,), 0)]
    stored = quality_snapshot_refresh(project=project)  # what the worker does
    shown, _ = quality_snapshot_for_page(project=project)
    assert shown.pk == stored.pk and len(computes) == 1
    assert len(sent) == 1  # current: nothing more to queue
    assert quality_snapshot_refresh(project=project).computed_at == stored.computed_at and len(computes) == 1


def test_an_out_of_date_snapshot_is_shown_with_its_age_and_a_refresh_queued(project_with_votes, computes, sent):
    project, segs = project_with_votes
    quality_snapshot_refresh(project=project)
    _vote(project, pair_create(project=project, segment_a=segs[2], segment_b=segs[3]), 1)
    sent.clear()
    _debounce_over(project)
    snapshot, count = quality_snapshot_for_page(project=project)
    assert (snapshot.judgement_count, count, len(computes)) == (2, 3, 1)
    assert sent == [(TASK_PROJECT_QUALITY_REFRESH, (project.pk,), quality_service.QUALITY_REFRESH_DELAY_S)]
    # Older than QUALITY_STALE_OK_S: still shown, never computed here; the refresh is asked to start at once.
    QualitySnapshot.objects.filter(pk=snapshot.pk).update(
        computed_at=timezone.now() - timedelta(seconds=QUALITY_STALE_OK_S + 1)
    )
    _debounce_over(project)
    snapshot, count = quality_snapshot_for_page(project=project)
    assert (snapshot.judgement_count, count, len(computes)) == (2, 3, 1)
    assert sent[-1] == (TASK_PROJECT_QUALITY_REFRESH, (project.pk,), 0)


def test_a_snapshot_stored_by_an_older_layout_is_not_shown_and_refreshed_at_once(project_with_votes, computes, sent):
    """A snapshot from before label_error existed (version 1) is not shown, even when its counts are current."""
    project, _ = project_with_votes
    snapshot = quality_snapshot_refresh(project=project)
    old = {
        **snapshot.data,
        "version": 1,
        "methods": {k: v for k, v in snapshot.data["methods"].items() if k != "label_error"},
    }
    QualitySnapshot.objects.filter(pk=snapshot.pk).update(data=old, computed_at=timezone.now())
    sent.clear()
    _debounce_over(project)
    shown, _ = quality_snapshot_for_page(project=project)
    assert shown is None and len(computes) == 1
    assert sent == [(TASK_PROJECT_QUALITY_REFRESH, (project.pk,), 0)]
    fresh = quality_snapshot_refresh(project=project)  # the worker's refresh: the stored layout is not current
    assert len(computes) == 2 and fresh.data["version"] == SNAPSHOT_VERSION
    assert "label_error" in fresh.data["methods"]


def test_completing_a_pair_queues_one_refresh_after_commit(django_capture_on_commit_callbacks, monkeypatch):
    sent = []
    monkeypatch.setattr(celery_app, "send_task", lambda name, **kw: sent.append((name, kw["args"], kw["countdown"])))
    project = make_project(votes_per_pair=1)
    segs = make_ready_segments(project, 4)
    cache.delete(f"quality-refresh:{project.pk}")
    first = pair_create(project=project, segment_a=segs[0], segment_b=segs[1])
    second = pair_create(project=project, segment_a=segs[2], segment_b=segs[3])
    with django_capture_on_commit_callbacks(execute=True):
        _vote(project, first, 1)
    with django_capture_on_commit_callbacks(execute=True):
        _vote(project, second, 1)
    assert sent == [
        (TASK_PROJECT_QUALITY_REFRESH, (project.pk,), quality_service.QUALITY_REFRESH_DELAY_S)
    ]  # the second is debounced
    cache.delete(f"quality-refresh:{project.pk}")


def test_a_broker_failure_does_not_fail_the_vote(monkeypatch):
    def boom(name, **kw):
        raise ConnectionError("broker down")

    monkeypatch.setattr(celery_app, "send_task", boom)
    cache.delete("quality-refresh:987654")
    assert quality_refresh_soon(project_id=987654) is False
    cache.delete("quality-refresh:987654")


def test_the_refresh_task_is_idempotent_and_ignores_deleted_projects(project_with_votes, computes):
    project, _ = project_with_votes
    assert tasks.project_quality_refresh(project.pk) == 2
    assert tasks.project_quality_refresh(project.pk) == 2
    assert len(computes) == 1
    assert tasks.project_quality_refresh(10**9) == 0


def test_price_and_method_settings(project_with_votes):
    project, _ = project_with_votes
    project_quality_settings_update(project=project, price_per_comparison=" 0.05 ")
    project.refresh_from_db()
    assert project.price_per_comparison == Decimal("0.0500")
    for bad in ("abc", "-1", "NaN", "100000"):
        with pytest.raises(ClipwiseError) as err:
            project_quality_settings_update(project=project, price_per_comparison=bad)
        assert err.value.field == "price_per_comparison"
    with pytest.raises(ClipwiseError):
        project_quality_settings_update(project=project, aggregation_method="coin-flip")
    project_quality_settings_update(project=project, aggregation_method=AggregationMethod.DAWID_SKENE)
    project.refresh_from_db()
    assert project.aggregation_method == "dawid_skene"


#: PostgreSQL's own per-annotator aggregate (window lag, percentile_cont): the reference the numpy figures must equal.
_ACTIVITY_REFERENCE_SQL = """
WITH j AS (
    SELECT j.annotator_id AS uid, j.choice, j.left_is_a, j.decision_ms, j.created_at, c.duration_s,
           j.created_at - lag(j.created_at) OVER (PARTITION BY j.annotator_id ORDER BY j.created_at, j.id) AS gap
    FROM annotation_judgement j
    JOIN annotation_pair p ON p.id = j.pair_id
    LEFT JOIN annotation_clip c ON c.segment_id = p.segment_a_id
    WHERE p.project_id = %(project)s AND p.kind IN ('production', 'overlap', 'honeypot')
      AND NOT EXISTS (SELECT 1 FROM annotation_judgementvoid v WHERE v.judgement_id = j.id)
)
SELECT uid, count(*),
       count(*) FILTER (WHERE choice = 'a'), count(*) FILTER (WHERE choice = 'b'),
       count(*) FILTER (WHERE choice = 'equal'), count(*) FILTER (WHERE choice = 'cant_tell'),
       count(*) FILTER (WHERE (choice = 'a' AND left_is_a) OR (choice = 'b' AND NOT left_is_a)),
       count(decision_ms),
       count(*) FILTER (WHERE decision_ms < duration_s * 1000),
       percentile_cont(0.5) WITHIN GROUP (ORDER BY decision_ms),
       sum(CASE WHEN gap IS NULL OR gap > make_interval(secs => 600) THEN coalesce(decision_ms, 0) / 1000.0
                ELSE extract(epoch FROM gap) END),
       min(created_at), max(created_at)
FROM j GROUP BY uid
"""


def test_the_annotator_figures_equal_postgresqls_own_aggregate_of_the_same_judgements():
    from django.db import connection
    from quality_fixtures import build_quality_project

    from annotation.labeling.voiding import judgement_void
    from annotation.models import Clip, Judgement
    from annotation.quality.answers import work_answers
    from annotation.quality.figures import annotator_activity

    qp = build_quality_project(seed=4, n_pairs=24, spread_days=2)
    judgement_void(
        judgement_id=Judgement.objects.filter(pair__kind="production").order_by("pk").first().pk,
        author=qp.pm,
        reason="Test.",
    )
    # Half the clips made long, so that the answers on their pairs count as faster than the clips.
    segments = sorted(Clip.objects.filter(segment__project=qp.project).values_list("segment_id", flat=True))
    Clip.objects.filter(segment_id__in=segments[::2]).update(duration_s=3600)
    figures = annotator_activity(work_answers(project=qp.project))
    with connection.cursor() as cur:
        cur.execute(_ACTIVITY_REFERENCE_SQL, {"project": qp.project.pk})
        rows = cur.fetchall()
    assert len(rows) == len(figures) >= 4
    keys = ("judgements", "a", "b", "equal", "cant_tell", "left", "timed", "too_fast")
    for uid, *values in rows:
        mine = figures[str(uid)]
        assert [mine[k] for k in keys] == list(values[: len(keys)]), uid
        median, active, first_at, last_at = values[len(keys) :]
        assert mine["median_ms"] == pytest.approx(median)
        assert mine["active_s"] == pytest.approx(float(active))
        assert (mine["first_at"], mine["last_at"]) == (first_at.isoformat(), last_at.isoformat())
    too_fast = sum(f["too_fast"] for f in figures.values())
    assert 0 < too_fast < sum(f["judgements"] for f in figures.values())


def test_the_portable_read_gives_the_same_arrays_as_the_postgresql_one():
    """The SQLite demo reads the answers through the ORM; PostgreSQL in one aggregated round trip per table."""
    import numpy as np
    from quality_fixtures import build_quality_project

    from annotation.labeling.voiding import judgement_void
    from annotation.models import Judgement
    from annotation.quality import answers as answers_module

    qp = build_quality_project(seed=5, n_pairs=20, spread_days=1)
    voided = Judgement.objects.filter(pair__kind="overlap").order_by("-pk").first().pk
    judgement_void(judgement_id=voided, author=qp.pm, reason="Test.")
    fast_pairs, fast_answers = answers_module._read_aggregated(project_id=qp.project.pk)
    orm_pairs, orm_answers = answers_module._read_orm(project=qp.project)
    by_pair, orm_by_pair = np.argsort(fast_pairs[0]), np.argsort(orm_pairs[0])
    for fast, orm in zip(fast_pairs, orm_pairs, strict=True):
        np.testing.assert_array_equal(fast[by_pair], orm[orm_by_pair])
    by_id, orm_by_id = np.argsort(fast_answers[0]), np.argsort(orm_answers[0])
    for fast, orm in zip(fast_answers, orm_answers, strict=True):
        np.testing.assert_array_equal(fast[by_id], orm[orm_by_id])
    assert (
        len(fast_answers[0])
        == Judgement.with_voided.filter(pair__project=qp.project).exclude(pair__kind="gold").count()
    )
    read = answers_module.work_answers(project=qp.project)
    assert voided not in read.ids  # a voided answer counts in no figure
    assert len(read) == Judgement.objects.filter(pair__project=qp.project).exclude(pair__kind="gold").count()
    assert (np.diff(read.created_us) >= 0).all()  # in time order


def test_a_refresh_that_finds_another_running_is_queued_again_once_however_many_arrive(
    project_with_votes, computes, sent
):
    project, _ = project_with_votes
    again = (TASK_PROJECT_QUALITY_REFRESH, (project.pk, True), quality_service.QUALITY_REFRESH_DELAY_S)
    with quality_service.quality_refresh_running(project_id=project.pk, lease_s=60) as alone:
        assert alone
        assert tasks.project_quality_refresh(project.pk) == -1  # another refresh holds the project
        assert sent == [again]  # this one waits its turn
        for _ in range(5):  # pages and votes keep asking while the long refresh runs
            assert tasks.project_quality_refresh(project.pk) == -1
        assert sent == [again]  # one waits; the others are dropped
        assert tasks.project_quality_refresh(project.pk, True) == -1  # the waiting one comes back too early
        assert sent == [again, again]
    assert computes == []
    assert tasks.project_quality_refresh(project.pk, True) == 2  # the lock is free: the waiting one computes
    assert len(computes) == 1
    assert tasks.project_quality_refresh(project.pk) == 2 and len(computes) == 1  # current: not again
    # Its turn is given up: the next one that finds a refresh running waits again.
    with quality_service.quality_refresh_running(project_id=project.pk, lease_s=60):
        assert tasks.project_quality_refresh(project.pk) == -1
    assert sent[-1] == again and len(sent) == 3


def test_quality_refreshes_go_to_their_own_queue_not_the_default_one():
    route = celery_app.amqp.router.route({}, TASK_PROJECT_QUALITY_REFRESH, (), {})
    assert route["queue"].name == "quality"
    assert celery_app.amqp.router.route({}, "annotation.tasks.leases_expire", (), {})["queue"].name == "default"


def test_a_method_switch_made_while_the_broker_was_down_is_applied_by_the_minutely_sweep(
    project_with_votes, monkeypatch, django_capture_on_commit_callbacks
):
    """Neither the switch nor a dashboard view could queue the rewrite: beat's sweep queues it, once it is done no more."""
    project, segs = project_with_votes
    _vote(project, pair_create(project=project, segment_a=segs[2], segment_b=segs[3]), 3)  # a complete pair
    quality_snapshot_refresh(project=project)
    prefs = project.pairs.filter(preference__isnull=False)
    assert prefs.count() == 1

    def down(name, **kw):
        raise ConnectionError("broker down")

    monkeypatch.setattr(celery_app, "send_task", down)
    monkeypatch.setattr(quality_service, "_refresh_seen", {})
    _debounce_over(project)
    with django_capture_on_commit_callbacks(execute=True):  # the switch's own queueing fails
        project_quality_settings_update(project=project, aggregation_method=AggregationMethod.DAWID_SKENE)
    published = []
    monkeypatch.setattr(
        celery_app, "send_task", lambda name, **kw: published.append((name, kw["args"], kw["countdown"]))
    )
    _debounce_over(project)
    other = make_project(name="Untouched")  # majority, no snapshot: its preferences are in its method already
    tasks.leases_expire()
    assert published == [(TASK_PROJECT_QUALITY_REFRESH, (project.pk,), 0)]
    assert other.pk not in [args[0] for _, args, _ in published]
    tasks.project_quality_refresh(project.pk)  # what the quality worker then runs
    assert set(prefs.values_list("preference__method", flat=True)) == {"dawid_skene"}
    published.clear()
    _debounce_over(project)
    tasks.leases_expire()
    assert published == []
