"""The integrity rules of annotation work (issue 15, findings 7 to 12): lease cap, client_id scope,
watching before answering, pausing the too fast, the pause message, gold rows left alone, lease_expired wording.

Each rule is tested on the one-statement PostgreSQL path and on the portable ORM path ("fast" and
"orm"), which must agree.
"""

import itertools
import re
import threading
import time
import uuid
from datetime import UTC, datetime, timedelta

import pytest
from django.contrib.auth.models import Group
from django.db import connection
from django.forms.models import model_to_dict
from django.test import Client
from django.utils import timezone

from annotation import tasks
from annotation.access.roles import ANNOTATOR, SYNTHETIC_ANNOTATOR
from annotation.core.errors import Conflict, NotAllowed
from annotation.labeling import judging, leasing
from annotation.labeling.aggregation import pair_aggregate
from annotation.labeling.judging import judgement_submit, pair_vote_follow_up, pairs_follow_up_due
from annotation.labeling.leasing import leases_expire, pair_next_for
from annotation.labeling.pairs import pair_create
from annotation.labeling.rules import answer_too_early, answer_too_fast, too_fast_pause_due
from annotation.models import Assignment, Judgement, Membership, Pair, Project, Slot
from qualification.services import gold_pair_create

from factories import make_project, make_qualified, make_ready_segments, make_user, quality_computed

pytestmark = pytest.mark.django_db

#: The placeholder clips of make_ready_segments last 1.5 s.
CLIP_S = 1.5


@pytest.fixture(params=["fast", "orm"])
def path(request, monkeypatch):
    """Run the test on the PostgreSQL one-statement path, or force the portable ORM path."""
    if request.param == "orm":
        monkeypatch.setattr(judging, "_submit_fast", lambda **kw: None)
        monkeypatch.setattr(
            leasing,
            "_lease_postgres",
            lambda *, annotator, project_id: leasing._lease_portable(
                annotator=annotator, project=Project.objects.get(pk=project_id)
            ),
        )
    return request.param


def _annotator(name, project):
    user = make_user(name, role=ANNOTATOR)
    make_qualified(user, project)
    return user


def _pairs(project, n_segments):
    segs = make_ready_segments(project, n_segments)
    return [pair_create(project=project, segment_a=a, segment_b=b) for a, b in itertools.combinations(segs, 2)]


def _submit(user, lease, *, choice="left", client_id=None, decision_ms=2000):
    return judgement_submit(
        annotator=user,
        assignment_token=lease.token,
        choice=choice,
        client_id=client_id or uuid.uuid4(),
        decision_ms=decision_ms,
    )


def _watched(lease, seconds=CLIP_S):
    """Backdate a lease as if it had been handed out `seconds` ago (instead of sleeping)."""
    Assignment.objects.filter(pk=lease.assignment_id).update(leased_at=timezone.now() - timedelta(seconds=seconds))


def _live(user):
    return Assignment.objects.filter(
        annotator=user, state=Assignment.State.LIVE, expires_at__gte=timezone.now()
    ).count()


# --- finding 7: at most max_live_leases live leases per annotator -------------------------------------


def test_an_annotator_asking_for_ten_pairs_without_answering_holds_at_most_two_live_leases(path):
    project = make_project()
    _pairs(project, 6)
    user = _annotator("hoarder", project)
    held, refused = [], []
    for _ in range(10):
        try:
            held.append(pair_next_for(annotator=user, project=project))
        except Conflict as exc:
            refused.append(exc)
    assert len(held) == 2 and _live(user) == 2
    assert len(refused) == 8 and {e.code for e in refused} == {"too_many_leases"}
    assert "Answer or leave the pair you have" in refused[0].message
    # Answering one frees its place at once; the next request gets a pair again.
    _submit(user, held[0])
    assert pair_next_for(annotator=user, project=project) is not None
    assert _live(user) == 2


def test_a_lease_that_ran_out_no_longer_counts_against_the_cap(path):
    project = make_project()
    _pairs(project, 6)
    user = _annotator("slow", project)
    first = pair_next_for(annotator=user, project=project)
    pair_next_for(annotator=user, project=project)
    past = timezone.now() - timedelta(seconds=1)
    Assignment.objects.filter(pk=first.assignment_id).update(expires_at=past)
    Slot.objects.filter(holder_id=first.assignment_id).update(lease_expires_at=past)
    assert pair_next_for(annotator=user, project=project) is not None


def test_the_lease_cap_is_a_project_setting(path):
    project = make_project(max_live_leases=4)
    _pairs(project, 6)
    user = _annotator("reader", project)
    for _ in range(4):
        pair_next_for(annotator=user, project=project)
    with pytest.raises(Conflict):
        pair_next_for(annotator=user, project=project)
    assert _live(user) == 4


def test_the_api_refuses_a_third_pair_with_409_too_many_leases():
    project = make_project()
    _pairs(project, 5)
    user = _annotator("alice", project)
    client = Client()
    client.force_login(user)
    url = f"/api/v1/projects/{project.pk}/next-pair"
    assert [client.post(url).status_code for _ in range(2)] == [200, 200]
    third = client.post(url)
    assert third.status_code == 409
    assert third.json()["code"] == "too_many_leases" and "Answer or leave" in third.json()["detail"]


@pytest.mark.django_db(transaction=True)
def test_racing_lease_requests_of_one_annotator_never_exceed_the_cap(path):
    assert connection.vendor == "postgresql"
    project = make_project()
    _pairs(project, 10)  # 45 pairs
    user = _annotator("racer", project)
    over: list[int] = []
    codes: list[str] = []

    for _round in range(6):
        barrier = threading.Barrier(5)

        def ask(barrier=barrier):
            try:
                barrier.wait()
                pair_next_for(annotator=user, project=project.pk)
                codes.append("leased")
            except Conflict as exc:
                codes.append(exc.code)
            finally:
                connection.close()

        threads = [threading.Thread(target=ask) for _ in range(5)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=60)
        if _live(user) > 2:
            over.append(_live(user))
        # Leave both pairs (as the page does on pagehide) and race again.
        tokens = [
            str(t) for t in Assignment.objects.filter(annotator=user, state="live").values_list("token", flat=True)
        ]
        leasing.leases_release(annotator=user, tokens=tokens)
    assert not over, f"more than 2 live leases after a race: {over}"
    assert codes.count("leased") == 12 and codes.count("too_many_leases") == 18


# --- finding 8: a client_id belongs to one lease ------------------------------------------------------


def test_a_client_id_reused_on_another_lease_is_refused_and_the_replay_on_the_same_lease_is_idempotent(path):
    project = make_project()
    _pairs(project, 4)
    user = _annotator("reuser", project)
    first, second = pair_next_for(annotator=user, project=project), pair_next_for(annotator=user, project=project)
    cid = uuid.uuid4()
    stored = _submit(user, first, client_id=cid)
    assert stored.created
    replay = _submit(user, first, client_id=cid)
    assert (replay.judgement_id, replay.created) == (stored.judgement_id, False)
    with pytest.raises(Conflict) as refused:
        _submit(user, second, client_id=cid)
    assert refused.value.code == "client_id_reused" and "another pair" in refused.value.message
    # The second pair's vote was not silently dropped: its lease is still open to a real answer.
    assert Assignment.objects.get(pk=second.assignment_id).state == Assignment.State.LIVE
    assert _submit(user, second).created
    assert Judgement.objects.filter(annotator=user).count() == 2


def test_the_api_answers_409_client_id_reused():
    project = make_project()
    _pairs(project, 4)
    user = _annotator("alice", project)
    client = Client()
    client.force_login(user)
    leases = [client.post(f"/api/v1/projects/{project.pk}/next-pair").json()["assignment"] for _ in range(2)]
    cid = str(uuid.uuid4())
    bodies = [{"assignment": a, "choice": "left", "client_id": cid, "decision_ms": 2000} for a in leases]
    assert client.post("/api/v1/judgements", bodies[0], content_type="application/json").status_code == 201
    again = client.post("/api/v1/judgements", bodies[0], content_type="application/json")
    assert again.status_code == 200 and again.json() == {"status": "duplicate"}
    other = client.post("/api/v1/judgements", bodies[1], content_type="application/json")
    assert other.status_code == 409 and other.json()["code"] == "client_id_reused"


# --- watching is required ----------------------------------------------------------------------------


@pytest.mark.parametrize(("seconds", "accepted"), [(0.0, False), (1.3, False), (1.4, True), (3.0, True)])
def test_an_answer_before_both_clips_played_once_is_refused(path, seconds, accepted):
    project = make_project(require_watching=True)
    _pairs(project, 3)
    user = _annotator("watcher", project)
    lease = pair_next_for(annotator=user, project=project)
    _watched(lease, seconds)
    if accepted:
        assert _submit(user, lease).created
        return
    with pytest.raises(Conflict) as refused:
        _submit(user, lease)
    assert refused.value.code == "answered_too_early"
    assert "Watch both clips" in refused.value.message
    # Nothing was stored and the lease still holds its slot: the same answer goes in once they have watched.
    assert not Judgement.objects.exists()
    assert Slot.objects.filter(holder_id=lease.assignment_id, filled=False).exists()
    _watched(lease)
    assert _submit(user, lease).created


def test_watching_is_measured_against_the_longer_clip(path):
    project = make_project(require_watching=True)
    pairs = _pairs(project, 3)
    user = _annotator("watcher", project)
    lease = pair_next_for(annotator=user, project=project)
    pair = next(p for p in pairs if p.pk == lease.pair_id)
    from annotation.models import Clip

    Clip.objects.filter(segment=pair.segment_b).update(duration_s=4.0)
    _watched(lease, 2.0)  # long enough for the 1.5 s clip, not for the 4 s one
    with pytest.raises(Conflict):
        _submit(user, lease)
    _watched(lease, 3.7)
    assert _submit(user, lease).created


def _sleep_until(t0, seconds):
    time.sleep(max(0.0, t0 + seconds - time.monotonic()))


@pytest.mark.django_db(transaction=True)  # real time: each lease and answer its own transaction, as on the site
def test_the_pair_fetched_ahead_starts_its_watching_time_after_the_pair_on_screen_so_prefetch_does_not_double_the_rate(
    path,
):
    # Both leases taken at once, as the label page does (the pair on screen and the one ahead), then both answered as
    # soon as the server allows: one watching time (0.9 x 1.5 s) must not buy two answers.
    project = make_project(require_watching=True)
    _pairs(project, 4)
    user = _annotator("doubler", project)
    # Times are measured from just after the leases were taken (the server's lease time is earlier), so a slow
    # machine only widens the margins of the answers that must be taken, never of those that must be refused.
    shown, ahead = pair_next_for(annotator=user, project=project), pair_next_for(annotator=user, project=project)
    t0 = time.monotonic()
    _sleep_until(t0, 1.4)
    assert _submit(user, shown).created
    with pytest.raises(Conflict) as early:
        _submit(user, ahead)
    assert early.value.code == "answered_too_early"
    _sleep_until(t0, 2.75)  # both pairs' watching times, one after the other: 2 x 0.9 x 1.5 s = 2.7 s
    assert _submit(user, ahead).created
    # The next pair fetched ahead waits for the one now on screen, whichever order the requests came in.
    third = pair_next_for(annotator=user, project=project)
    fourth = pair_next_for(annotator=user, project=project)
    t3 = time.monotonic()
    _sleep_until(t3, 1.4)
    assert _submit(user, third).created
    with pytest.raises(Conflict):
        _submit(user, fourth)


@pytest.mark.django_db(transaction=True)
def test_an_annotator_who_watches_each_pair_in_turn_is_never_refused_with_a_pair_fetched_ahead(path):
    project = make_project(require_watching=True)
    _pairs(project, 4)
    user = _annotator("honest", project)
    shown = pair_next_for(annotator=user, project=project)
    for _ in range(3):
        ahead = pair_next_for(annotator=user, project=project)  # fetched while `shown` plays
        time.sleep(CLIP_S + 0.05)  # `shown` plays through, then it is answered and `ahead` comes on screen
        assert _submit(user, shown).created
        shown = ahead
    time.sleep(CLIP_S + 0.05)
    assert _submit(user, shown).created


def test_a_project_that_does_not_require_watching_takes_an_answer_at_once(path):
    project = make_project(require_watching=False)
    _pairs(project, 3)
    user = _annotator("quick", project)
    assert _submit(user, pair_next_for(annotator=user, project=project)).created


def test_synthetic_annotators_are_exempt_from_watching_and_the_speed_check(path):
    project = make_project(require_watching=True, too_fast_window=5)
    _pairs(project, 5)
    bot = make_user("synthetic-oracle-1")
    bot.groups.add(Group.objects.get_or_create(name=SYNTHETIC_ANNOTATOR)[0])
    make_qualified(bot, project)
    for _ in range(8):
        assert _submit(bot, pair_next_for(annotator=bot, project=project), decision_ms=1).created
    assert Membership.objects.get(user=bot).status == Membership.Status.ACTIVE
    assert not Judgement.objects.filter(flagged=True).exists()


def test_the_api_refuses_an_early_answer_with_409_answered_too_early():
    project = make_project(require_watching=True)
    _pairs(project, 3)
    user = _annotator("alice", project)
    client = Client()
    client.force_login(user)
    a = client.post(f"/api/v1/projects/{project.pk}/next-pair").json()["assignment"]
    body = {"assignment": a, "choice": "left", "client_id": str(uuid.uuid4()), "decision_ms": 2000}
    early = client.post("/api/v1/judgements", body, content_type="application/json")
    assert early.status_code == 409 and early.json()["code"] == "answered_too_early"
    Assignment.objects.filter(token=a).update(leased_at=timezone.now() - timedelta(seconds=2))
    assert client.post("/api/v1/judgements", body, content_type="application/json").status_code == 201


def test_new_projects_require_watching_and_check_speed_by_default():
    project = Project.objects.create(name="defaults")
    assert project.require_watching and project.max_live_leases == 2
    assert (project.too_fast_window, project.too_fast_share, project.min_decision_ms) == (20, 0.5, 1000)


def test_the_watching_rule_in_python():
    t0 = datetime(2026, 1, 1, tzinfo=UTC)
    at = lambda s: t0 + timedelta(seconds=s)  # noqa: E731
    assert answer_too_early(served_at=t0, duration_s=1.5, now=at(1.34))
    assert not answer_too_early(served_at=t0, duration_s=1.5, now=at(1.35))
    assert not answer_too_early(served_at=t0, duration_s=None, now=t0)
    fast = dict(served_at=t0, answered_at=at(10), duration_s=1.5, min_decision_ms=1000)
    assert answer_too_fast(decision_ms=50, **fast) and not answer_too_fast(decision_ms=1500, **fast)
    assert not answer_too_fast(decision_ms=None, **fast)
    assert answer_too_fast(decision_ms=5000, **{**fast, "answered_at": at(0.2)})  # the server's clock decides too
    assert too_fast_pause_due(too_fast=[True] * 11 + [False] * 9, window=20, share=0.5)
    assert not too_fast_pause_due(too_fast=[True] * 10 + [False] * 10, window=20, share=0.5)
    assert not too_fast_pause_due(too_fast=[True] * 19, window=20, share=0.5)  # not a full window yet
    assert not too_fast_pause_due(too_fast=[True] * 20, window=0, share=0.5)  # off


# --- finding 9: too-fast annotators are paused -------------------------------------------------------


def _work_until_paused(project, user, *, limit, decision_ms, watch_s):
    answered = 0
    while answered < limit:
        try:
            lease = pair_next_for(annotator=user, project=project)
        except NotAllowed as exc:
            assert exc.code == "paused"
            return answered, exc
        if lease is None:
            break
        if watch_s:
            _watched(lease, watch_s)
        _submit(user, lease, decision_ms=decision_ms)
        answered += 1
    return answered, None


def test_a_bot_answering_in_50_ms_is_paused_before_its_40th_answer_and_its_answers_flagged(path):
    project = make_project(require_watching=False, too_fast_window=20, too_fast_share=0.5, votes_per_pair=1)
    _pairs(project, 11)  # 55 pairs
    bot = _annotator("bot", project)
    answered, refused = _work_until_paused(project, bot, limit=50, decision_ms=50, watch_s=0)
    assert refused is not None and answered < 40
    assert answered == 20  # judged as soon as the window is full
    membership = Membership.objects.get(user=bot)
    assert membership.status == Membership.Status.PAUSED
    assert "too fast" in membership.status_reason.lower() and "20 of the last 20" in membership.status_reason
    assert Judgement.objects.filter(annotator=bot, flagged=True).count() == 20  # kept, flagged for review
    assert "paused for review" in refused.message and "20" not in refused.message


def test_a_bot_that_reports_a_slow_decision_but_answers_at_once_is_paused_too(path):
    project = make_project(require_watching=False, too_fast_window=20, votes_per_pair=1)
    _pairs(project, 11)
    bot = _annotator("liar", project)
    answered, refused = _work_until_paused(project, bot, limit=50, decision_ms=5000, watch_s=0)
    assert refused is not None and answered == 20


def test_an_honest_annotator_who_watches_is_never_paused(path):
    project = make_project(require_watching=True, too_fast_window=20, votes_per_pair=1)
    _pairs(project, 11)
    honest = _annotator("honest", project)
    answered, refused = _work_until_paused(project, honest, limit=45, decision_ms=1600, watch_s=CLIP_S)
    assert refused is None and answered == 45
    assert Membership.objects.get(user=honest).status == Membership.Status.ACTIVE
    assert not Judgement.objects.filter(annotator=honest, flagged=True).exists()


def test_after_the_pm_lifts_a_speed_pause_the_count_starts_over(path):
    project = make_project(require_watching=False, too_fast_window=20, votes_per_pair=1)
    _pairs(project, 11)
    bot = _annotator("bot", project)
    assert _work_until_paused(project, bot, limit=50, decision_ms=50, watch_s=0)[0] == 20
    Membership.objects.filter(user=bot).update(status=Membership.Status.ACTIVE, status_reason="")
    # The flagged answers are not counted again: 20 new too-fast answers are needed for another pause.
    answered, refused = _work_until_paused(project, bot, limit=30, decision_ms=50, watch_s=0)
    assert refused is not None and answered == 20


# --- finding 10: the pause message -------------------------------------------------------------------


def test_a_paused_annotator_is_told_their_work_is_under_review_never_their_score():
    project = make_project()
    _pairs(project, 3)
    user = _annotator("paused", project)
    reason = "Honeypot accuracy 3 of 5 (60%) is below the project's minimum of 80%; 4 judgements are flagged."
    Membership.objects.filter(user=user).update(status=Membership.Status.PAUSED, status_reason=reason)
    with pytest.raises(NotAllowed) as refused:
        pair_next_for(annotator=user, project=project)
    assert refused.value.message == (
        f"Your work on {project.name!r} is paused for review. Your project manager will look at it; "
        "you will be able to continue if the pause is lifted."
    )
    client = Client()
    client.force_login(user)
    api = client.post(f"/api/v1/projects/{project.pk}/next-pair")
    assert api.status_code == 403 and "3 of 5" not in api.json()["detail"]
    for url in ("/", f"/projects/{project.pk}/work/"):
        page = client.get(url).content.decode()
        assert "paused for review" in page.lower() and "3 of 5" not in page and "Honeypot" not in page, url
    # The PM still sees the reason.
    pm = make_user("pm", role="project manager")
    client.force_login(pm)
    quality_computed(project)  # the dashboard's annotator table comes with the quality worker's snapshot
    assert "Honeypot accuracy 3 of 5" in client.get(f"/projects/{project.pk}/dashboard/").content.decode()


# --- finding 11: gold rows untouched by the sweeps ---------------------------------------------------


def _gold_rows(project):
    pairs = [model_to_dict(p) for p in Pair.objects.filter(project=project, kind=Pair.Kind.GOLD).order_by("pk")]
    slots = list(Slot.objects.filter(pair__kind=Pair.Kind.GOLD).order_by("pk").values())
    full = list(Pair.objects.filter(project=project, kind=Pair.Kind.GOLD).order_by("pk").values())
    return pairs, slots, full


def test_the_follow_up_sweep_and_the_lease_sweep_leave_gold_pairs_byte_for_byte_unchanged(path):
    project = make_project()
    segs = make_ready_segments(project, 8)
    for i in range(3):
        gold_pair_create(
            project=project, segment_a=segs[2 * i], segment_b=segs[2 * i + 1], correct="a", explanation="x"
        )
    pair_create(project=project, segment_a=segs[6], segment_b=segs[7])
    user = _annotator("alice", project)
    lease = pair_next_for(annotator=user, project=project)
    past = timezone.now() - timedelta(seconds=1)
    Assignment.objects.filter(pk=lease.assignment_id).update(expires_at=past)
    Slot.objects.filter(holder_id=lease.assignment_id).update(lease_expires_at=past)
    before = _gold_rows(project)
    assert pairs_follow_up_due() == 0  # a gold pair (0 of 0 votes) is not "due"
    assert leases_expire() == 1
    tasks.leases_expire()  # the beat task: the lease sweep, then the follow-up sweep
    for gold in Pair.objects.filter(kind=Pair.Kind.GOLD):
        pair_vote_follow_up(pair_id=gold.pk)
        assert pair_aggregate(pair=gold) is None
    assert _gold_rows(project) == before


# --- finding 12: lease_expired says why ---------------------------------------------------------------


def test_a_late_answer_is_told_the_remaining_votes_are_held_by_others_or_that_the_pair_has_all_its_votes(path):
    project = make_project(votes_per_pair=1)
    segs = make_ready_segments(project, 2)
    pair = pair_create(project=project, segment_a=segs[0], segment_b=segs[1])
    alice, bob = _annotator("alice", project), _annotator("bob", project)
    late = pair_next_for(annotator=alice, project=project)
    past = timezone.now() - timedelta(seconds=1)
    Assignment.objects.filter(pk=late.assignment_id).update(expires_at=past)
    Slot.objects.filter(pair=pair).update(lease_expires_at=past)
    bobs = pair_next_for(annotator=bob, project=project)
    assert bobs.pair_id == pair.pk
    with pytest.raises(Conflict) as held:
        _submit(alice, late)
    assert held.value.code == "lease_expired"
    assert "remaining votes are held by other annotators right now" in held.value.message
    assert "has all its votes" not in held.value.message
    _submit(bob, bobs)
    with pytest.raises(Conflict) as full:
        _submit(alice, late)
    assert full.value.code == "lease_expired" and "has all its votes now" in full.value.message


# --- honeypots from the first answers, at the project's rate, on each annotator's own schedule ---------


def _honeypot_project(rate, *, n_work, n_honeypots):
    """A project at honeypot_rate `rate`: n_work work pairs (overlap first in the serving order), n_honeypots honeypots."""
    project = make_project(honeypot_rate=rate, require_watching=False, too_fast_window=0, max_live_leases=2)
    segs = make_ready_segments(project, 24)
    work = list(itertools.islice(itertools.combinations(segs[2:], 2), n_work))
    for k, (a, b) in enumerate(work):
        # Half overlap pairs: the serving order puts them all first (the order that used to keep honeypots back).
        pair_create(
            project=project, segment_a=a, segment_b=b, kind=Pair.Kind.OVERLAP if k % 2 else Pair.Kind.PRODUCTION
        )
    for _ in range(n_honeypots):
        pair_create(project=project, segment_a=segs[0], segment_b=segs[1], kind=Pair.Kind.HONEYPOT)
    return project


def _served_kinds(user, project, n):
    """Lease and answer n pairs; the kind of each, in the order served."""
    kinds = []
    for _ in range(n):
        lease = pair_next_for(annotator=user, project=project)
        kinds.append(Pair.objects.get(pk=lease.pair_id).kind)
        _submit(user, lease)
    return kinds


def test_honeypots_come_from_the_first_answers_at_the_project_rate_with_bounded_random_gaps(path):
    project = _honeypot_project(0.2, n_work=120, n_honeypots=60)
    schedules = []
    for name in ("ann", "bea"):
        kinds = _served_kinds(_annotator(name, project), project, 100)
        at = [k for k, kind in enumerate(kinds) if kind == Pair.Kind.HONEYPOT]
        gaps = [b - a - 1 for a, b in itertools.pairwise(at)]
        # The first within FIRST_HONEYPOT_WITHIN answers; then work gaps uniform on 0 .. 2 / 0.2 - 2 = 8 (mean 4).
        assert at and at[0] < 10, at
        assert max(gaps) <= 8, gaps
        assert 12 <= len(at) <= 32, at  # one in five on average: 20 expected, at least 1 + 90 // 9 = 11 by the bound
        schedules.append(at)
    assert schedules[0] != schedules[1]  # each annotator draws their own schedule


def test_no_honeypot_is_served_ahead_of_work_at_rate_zero_and_one_is_served_when_no_work_is_left(path):
    project = _honeypot_project(0.0, n_work=6, n_honeypots=2)
    user = _annotator("zed", project)
    kinds = _served_kinds(user, project, 7)
    assert kinds == [Pair.Kind.OVERLAP] * 3 + [Pair.Kind.PRODUCTION] * 3 + [Pair.Kind.HONEYPOT]
    assert Membership.objects.get(project=project, user=user).honeypot_due_in is None


def test_a_honeypot_is_served_through_the_same_api_with_the_same_fields_and_url_shapes(path):
    project = _honeypot_project(1.0, n_work=4, n_honeypots=4)  # at rate 1 every pair is a honeypot while one is free
    user = _annotator("hal", project)
    client = Client()
    client.force_login(user)
    url = f"/api/v1/projects/{project.pk}/next-pair"
    honeypot = client.post(url)
    Project.objects.filter(pk=project.pk).update(honeypot_rate=0.0)
    work = client.post(url)
    assert honeypot.status_code == work.status_code == 200
    kinds = Assignment.objects.filter(annotator=user).order_by("id").values_list("pair__kind", flat=True)
    assert list(kinds) == [Pair.Kind.HONEYPOT, Pair.Kind.OVERLAP]

    def shape(value):
        """The fields of a response, with the type of each value and the shape of each string (words blanked)."""
        if isinstance(value, dict):
            return {k: shape(v) for k, v in value.items()}
        return re.sub(r"[\w-]+", "x", value) if isinstance(value, str) else type(value).__name__

    assert shape(honeypot.json()) == shape(work.json())
    assert sorted(honeypot.headers) == sorted(work.headers)
