"""The lease's two statements: the 16 best candidates first, then a wide window when those are all taken.

The second statement used to test every open pair and sort them all (2.0-2.4 s at a million
pairs); it is now a window of LEASE_WIDE_WINDOW candidates too. These check what an annotator
notices: a pair is still found when every one of the best 16 is locked by other leases in flight,
a honeypot still comes when no work is left, and only more than the wide window locked at once
comes back empty.
"""

import psycopg
import pytest
from django.db import connection

from annotation.access.roles import ANNOTATOR
from annotation.labeling import sql
from annotation.labeling.leasing import pair_next_for
from annotation.labeling.pairs import pair_create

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


def test_more_locked_than_the_wide_window_comes_back_empty_until_they_are_free(monkeypatch):
    monkeypatch.setattr(sql, "LEASE_SQL", {
        soft: (sql.lease_sql(2, soft_commit=soft, last_resort=False), sql.lease_sql(4, soft_commit=soft, last_resort=True))
        for soft in (True, False)
    })  # fmt: skip
    from annotation.labeling import leasing

    monkeypatch.setattr(leasing, "LEASE_SQL", sql.LEASE_SQL)
    project = make_project(overlap_fraction=0.0, honeypot_rate=0.0)
    pairs = _pairs(project, 6)
    user = make_user("unlucky", role=ANNOTATOR)
    make_qualified(user, project)
    held = InFlight([p.pk for p in pairs[:4]])
    try:
        assert pair_next_for(annotator=user, project=project) is None  # the 5th and 6th lie beyond the window
    finally:
        held.release()
    lease = pair_next_for(annotator=user, project=project)
    assert lease is not None and lease.pair_id == pairs[0].pk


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
