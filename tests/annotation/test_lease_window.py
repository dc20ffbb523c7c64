"""The lease's two statements: the 16 best candidates first, then a wide window when those are all taken.

The second statement used to test every open pair and sort them all (2.0-2.4 s at a million
pairs); it is now a window of LEASE_WIDE_WINDOW candidates too, and every walk of work pairs is
bounded by the rows it reads (the best, the last, a random stretch). These check what an
annotator notices: a pair is still found when every one of the best 16 is locked by other leases
in flight, a honeypot still comes when no work is left, only more than the walks can reach locked
at once comes back empty, and an annotator who has seen the whole front of the serving order
still gets the pairs left for them at its end or in the middle.
"""

from datetime import timedelta

import psycopg
import pytest
from django.db import connection
from django.utils import timezone

from annotation.access.roles import ANNOTATOR
from annotation.labeling import sql
from annotation.labeling.leasing import pair_next_for
from annotation.labeling.pairs import pair_create
from annotation.models import Assignment

from factories import make_project, make_qualified, make_ready_segments, make_user

pytestmark = pytest.mark.django_db(transaction=True)


def _pairs(project, n: int) -> list:
    segs = make_ready_segments(project, 2 * n)
    return [pair_create(project=project, segment_a=segs[2 * i], segment_b=segs[2 * i + 1]) for i in range(n)]


class InFlight:
    """Another connection holding the slots of some pairs FOR UPDATE, as leases in flight do."""

    def __init__(self, pair_ids: list[int]) -> None:
        params = connection.get_connection_params()
        self.conn = psycopg.connect(**{k: v for k, v in params.items() if k != "cursor_factory"})
        self.conn.execute("SELECT id FROM annotation_slot WHERE pair_id = ANY(%s) FOR UPDATE", [pair_ids])

    def release(self) -> None:
        self.conn.rollback()
        self.conn.close()


def test_with_the_best_16_pairs_locked_the_lease_finds_the_17th():
    project = make_project(overlap_fraction=0.0, honeypot_rate=0.0)
    pairs = _pairs(project, sql.LEASE_WINDOW + 2)  # served in id order: same priority, kind and votes
    user = make_user("patient", role=ANNOTATOR)
    make_qualified(user, project)
    held = InFlight([p.pk for p in pairs[: sql.LEASE_WINDOW]])
    try:
        lease = pair_next_for(annotator=user, project=project)
    finally:
        held.release()
    assert lease is not None and lease.pair_id == pairs[sql.LEASE_WINDOW].pk


def _small_walks(monkeypatch, *, window=2, walk=2, wide_window=4, wide_walk=4, sample=0) -> None:
    """Lease statements with walks short enough to run past in a test (the real ones read thousands of pairs)."""
    from annotation.labeling import leasing

    statements = {
        soft: (
            sql.lease_sql(window, walk=walk, soft_commit=soft, last_resort=False),
            sql.lease_sql(wide_window, walk=wide_walk, soft_commit=soft, last_resort=True, sample=sample),
        )
        for soft in (True, False)
    }
    monkeypatch.setattr(sql, "LEASE_SQL", statements)
    monkeypatch.setattr(leasing, "LEASE_SQL", statements)


def _seen(user, pairs) -> None:
    """The annotator was shown these pairs (answered leases): the lease never offers them again."""
    now = timezone.now()
    Assignment.objects.bulk_create(
        Assignment(pair=p, annotator=user, left_is_a=True, state="submitted", leased_at=now, expires_at=now + timedelta(minutes=1))
        for p in pairs
    )  # fmt: skip


class FixedDraws:
    """Stands in for leasing's random draws, so a test knows where the random stretch starts."""

    def __init__(self, u: float) -> None:
        self.u = u

    def random(self) -> float:
        return self.u


def test_more_locked_than_the_walks_reach_comes_back_empty_until_they_are_free(monkeypatch):
    _small_walks(monkeypatch)  # the best 4 and the last 4 of the serving order, no random stretch
    project = make_project(overlap_fraction=0.0, honeypot_rate=0.0)
    pairs = _pairs(project, 10)
    user = make_user("unlucky", role=ANNOTATOR)
    make_qualified(user, project)
    held = InFlight([p.pk for p in pairs[:4] + pairs[6:]])
    try:
        assert pair_next_for(annotator=user, project=project) is None  # the 5th and 6th lie between the walks
    finally:
        held.release()
    lease = pair_next_for(annotator=user, project=project)
    assert lease is not None and lease.pair_id == pairs[0].pk


def test_an_annotator_who_has_seen_the_front_of_the_order_gets_the_pairs_left_at_its_end(monkeypatch):
    _small_walks(monkeypatch)
    project = make_project(overlap_fraction=0.0, honeypot_rate=0.0)
    pairs = _pairs(project, 12)
    user = make_user("diligent", role=ANNOTATOR)
    make_qualified(user, project)
    _seen(user, pairs[:10])  # far more than either statement walks from the front
    first = pair_next_for(annotator=user, project=project)
    assert first is not None and first.pair_id == pairs[10].pk  # the best of the two left
    Assignment.objects.filter(pk=first.assignment_id).update(state="submitted")
    second = pair_next_for(annotator=user, project=project)
    assert second is not None and second.pair_id == pairs[11].pk
    Assignment.objects.filter(pk=second.assignment_id).update(state="submitted")
    assert pair_next_for(annotator=user, project=project) is None  # all seen: nothing waiting


@pytest.mark.parametrize(
    ("left", "start", "found"),
    [
        (15, 12, True),  # the stretch 12..19 holds the one pair left
        (15, 0, False),  # 0..7 does not: the lease comes back empty (the page asks again)
        (2, 27, True),  # 27, 28, 29, then round to 0..4
    ],
)
def test_the_random_stretch_finds_a_pair_left_in_the_middle_where_it_starts(monkeypatch, left, start, found):
    from annotation.labeling import leasing

    _small_walks(monkeypatch, sample=8)
    project = make_project(overlap_fraction=0.0, honeypot_rate=0.0)
    pairs = _pairs(project, 30)
    assert [p.pk for p in pairs] == list(range(pairs[0].pk, pairs[0].pk + 30))  # ids in a row, so u picks a pair
    user = make_user("thorough", role=ANNOTATOR)
    make_qualified(user, project)
    _seen(user, pairs[:left] + pairs[left + 1 :])
    monkeypatch.setattr(leasing, "_draw", FixedDraws((start + 0.5) / 30))
    lease = pair_next_for(annotator=user, project=project)
    assert (lease.pair_id if lease else None) == (pairs[left].pk if found else None)


def test_the_real_statements_serve_the_one_pair_left_among_many_seen():
    project = make_project(overlap_fraction=0.0, honeypot_rate=0.0)
    pairs = _pairs(project, 40)
    user = make_user("everywhere", role=ANNOTATOR)
    make_qualified(user, project)
    _seen(user, pairs[:25] + pairs[26:])
    lease = pair_next_for(annotator=user, project=project)
    assert lease is not None and lease.pair_id == pairs[25].pk


def test_a_honeypot_is_the_last_resort_when_no_work_is_left():
    project = make_project(overlap_fraction=0.0, honeypot_rate=0.05)
    segs = make_ready_segments(project, 4)
    work = pair_create(project=project, segment_a=segs[0], segment_b=segs[1])
    honeypot = pair_create(project=project, segment_a=segs[2], segment_b=segs[3], kind="honeypot")
    user = make_user("thorough", role=ANNOTATOR)
    membership = make_qualified(user, project)
    membership.honeypot_due_in = 30  # not due for a long while
    membership.save(update_fields=["honeypot_due_in"])
    first = pair_next_for(annotator=user, project=project)
    second = pair_next_for(annotator=user, project=project)
    assert (first.pair_id, second.pair_id) == (work.pk, honeypot.pk)


def test_the_random_stretch_index_covers_exactly_the_work_kinds_the_lease_serves():
    """pair_open_work_idx is used only while its condition matches the statement's literal list of kinds."""
    from annotation.labeling.rules import WORK_KINDS
    from annotation.models import Pair

    (index,) = [i for i in Pair._meta.indexes if i.name == "pair_open_work_idx"]
    assert dict(index.condition.children) == {"state": "open", "kind__in": list(WORK_KINDS)}
    assert "p.kind IN ('production', 'overlap')" in sql.OPEN_WORK_LITERAL and set(WORK_KINDS) == {
        "production",
        "overlap",
    }
