"""The qualification test: drawn from gold pairs, served one item at a time, scored on the server, retries."""

import re
from datetime import timedelta

import pytest
from django.test import Client
from django.utils import timezone

from annotation.access.invitations import invitation_create
from annotation.core.errors import ClipwiseError, Conflict, NotAllowed
from annotation.models import Membership
from qualification.models import GoldPair, QualificationAttempt, QualificationItem
from qualification.services import (
    attempt_answers_shown,
    attempt_start,
    attempt_submit,
    gold_pair_create,
    item_answer,
    item_next,
    qualification_status,
)

from factories import make_project, make_ready_segments, make_user

pytestmark = pytest.mark.django_db


@pytest.fixture
def project():
    project = make_project(qualification_size=20, qualification_cooldown_minutes=30, qualification_max_attempts=2)
    segs = make_ready_segments(project, 48)
    for n in range(24):  # every clip in one gold pair only
        gold_pair_create(project=project, segment_a=segs[2 * n], segment_b=segs[2 * n + 1],
                         correct="a" if n % 3 else "equal", explanation=f"Explanation {n}")  # fmt: skip
    return project


@pytest.fixture
def annotator(project):
    user = make_user("ann")
    Membership.objects.create(project=project, user=user)
    return user


def _screen(item, *, right: bool = True) -> str:
    """The item's right (or a wrong) answer in screen terms."""
    answer = item.gold.correct
    if not right:
        answer = "b" if answer != "b" else "a"
    return answer if answer == "equal" else ("left" if (answer == "a") == item.left_is_a else "right")


def _answer(attempt, n_right: int) -> None:
    """Answer the items as they are served: the first n_right right and the rest wrong, in screen terms."""
    for k in range(attempt.total):
        served = item_next(annotator=attempt.annotator, attempt=attempt)
        item = QualificationItem.objects.select_related("gold").get(pk=served.item.pk)
        assert item.position == k + 1
        screen = _screen(item, right=k < n_right)
        item_answer(annotator=attempt.annotator, item_token=item.token, choice=screen, decision_ms=1500)


@pytest.mark.parametrize("n_right, passed", [(20, True), (19, True), (18, False), (0, False)])
def test_pass_needs_strictly_more_than_ninety_percent(project, annotator, n_right, passed):
    attempt = attempt_start(annotator=annotator, project=project)
    assert attempt.items.count() == 20
    _answer(attempt, n_right)
    attempt = attempt_submit(annotator=annotator, attempt=attempt)
    assert (attempt.correct_count, attempt.passed) == (n_right, passed)
    assert Membership.objects.get(user=annotator).qualified_at is not None if passed else True
    assert (Membership.objects.get(user=annotator).qualified_at is not None) == passed
    assert attempt.items.filter(correct=False).count() == 20 - n_right


def test_submit_refuses_unanswered_items(project, annotator):
    attempt = attempt_start(annotator=annotator, project=project)
    first = item_next(annotator=annotator, attempt=attempt).item
    item_answer(annotator=annotator, item_token=first.token, choice="left", decision_ms=10)
    with pytest.raises(ClipwiseError, match="Answer every item"):
        attempt_submit(annotator=annotator, attempt=attempt)


def test_retry_waits_for_the_cooldown_and_attempts_are_capped(project, annotator):
    attempt = attempt_start(annotator=annotator, project=project)
    _answer(attempt, 10)
    attempt_submit(annotator=annotator, attempt=attempt)
    with pytest.raises(Conflict, match="retry the test in about 30 minutes"):
        attempt_start(annotator=annotator, project=project)
    QualificationAttempt.objects.update(submitted_at=timezone.now() - timedelta(minutes=31))
    second = attempt_start(annotator=annotator, project=project)
    assert second.number == 2
    _answer(second, 12)
    attempt_submit(annotator=annotator, attempt=second)
    QualificationAttempt.objects.update(submitted_at=timezone.now() - timedelta(hours=2))
    assert qualification_status(annotator=annotator, project=project).state == "no_attempts_left"
    with pytest.raises(NotAllowed, match="all 2 attempts"):
        attempt_start(annotator=annotator, project=project)


def test_resuming_returns_the_open_attempt_and_answers_lock_after_submit(project, annotator):
    first = attempt_start(annotator=annotator, project=project)
    assert attempt_start(annotator=annotator, project=project).pk == first.pk
    _answer(first, 20)
    attempt_submit(annotator=annotator, attempt=first)
    with pytest.raises(Conflict, match="submitted"):
        item_answer(annotator=annotator, item_token=first.items.first().token, choice="left", decision_ms=1)


def test_too_few_gold_pairs_says_what_the_pm_must_do(annotator, project):
    GoldPair.objects.filter(pk__in=list(GoldPair.objects.values_list("pk", flat=True)[:10])).update(active=False)
    with pytest.raises(ClipwiseError, match="has 14 qualification gold pairs .* needs 20"):
        attempt_start(annotator=annotator, project=project)


def test_someone_elses_item_is_refused(project, annotator):
    attempt = attempt_start(annotator=annotator, project=project)
    other = make_user("other")
    with pytest.raises(NotAllowed):
        item_answer(annotator=other, item_token=attempt.items.first().token, choice="left", decision_ms=1)


def test_the_test_page_holds_no_item_and_the_api_serves_one_at_a_time(project, annotator):
    client = Client()
    client.force_login(annotator)
    r = client.post(f"/projects/{project.pk}/qualification/")
    assert r.status_code == 302
    html = client.get(r["Location"]).content.decode()
    attempt = QualificationAttempt.objects.get()
    # Before the test starts the page holds no item, no token and no media URL.
    assert "/m/" not in html and "/media/" not in html and "qualification-items" not in html
    for item in attempt.items.all():
        assert str(item.token) not in html
    lowered = html.lower()
    for word in ("gold", "correct", "explanation", "honeypot"):
        assert word not in lowered, f"the test page mentions {word!r}"

    next_url = f"/api/v1/qualification/attempts/{attempt.pk}/next"
    first = client.post(next_url, content_type="application/json").json()
    assert first["done"] is False and first["answered"] == 0 and first["total"] == 20
    item = first["item"]
    assert set(item) == {"token", "position", "left", "right", "fps", "duration_s"} and item["position"] == 1
    # Media URLs are opaque and of this presentation: no clip, gold, pair or file name in them.
    for side in ("left", "right"):
        assert re.fullmatch(r"/m/[A-Za-z0-9_.\-]+", item[side]["video"]), item[side]["video"]
        assert "clip" not in item[side]["video"]
    # Asking again before answering gives the same item, never the next one.
    assert client.post(next_url, content_type="application/json").json()["item"]["token"] == item["token"]
    assert QualificationItem.objects.filter(attempt=attempt, served_at__isnull=False).count() == 1
    r = client.post(
        f"/api/v1/qualification/items/{item['token']}/answer", {"choice": "left"}, content_type="application/json"
    )
    assert r.status_code == 200
    second = client.post(next_url, content_type="application/json").json()["item"]
    assert second["position"] == 2 and second["token"] != item["token"]
    # Screen order is randomised per presentation: not all items show A on the left.
    assert set(attempt.items.values_list("left_is_a", flat=True)) == {True, False}


def test_an_item_not_served_yet_cannot_be_answered_and_answers_are_final(project, annotator):
    attempt = attempt_start(annotator=annotator, project=project)
    later = attempt.items.get(position=5)
    with pytest.raises(Conflict, match="not been shown yet"):
        item_answer(annotator=annotator, item_token=later.token, choice="left", decision_ms=1)
    first = item_next(annotator=annotator, attempt=attempt).item
    item_answer(annotator=annotator, item_token=first.token, choice="left", decision_ms=1)
    item_answer(annotator=annotator, item_token=first.token, choice="left", decision_ms=1)  # a retried request
    with pytest.raises(Conflict, match="answered already"):
        item_answer(annotator=annotator, item_token=first.token, choice="right", decision_ms=1)


def test_a_retry_draws_unseen_items_and_never_one_whose_answer_was_shown(project, annotator):
    project.qualification_size = 10
    project.qualification_cooldown_minutes = 0
    project.qualification_max_attempts = 5
    project.save()
    first = attempt_start(annotator=annotator, project=project)
    _answer(first, 7)
    attempt_submit(annotator=annotator, attempt=first)
    wrong = list(first.items.filter(correct=False))
    attempt_answers_shown(attempt=first, items=wrong)  # the result page showed their answers
    first_gold = set(first.items.values_list("gold_id", flat=True))
    # 24 gold pairs: 10 seen, 14 unseen. The retry takes 10 unseen ones.
    second = attempt_start(annotator=annotator, project=project)
    second_gold = set(second.items.values_list("gold_id", flat=True))
    assert not second_gold & first_gold
    _answer(second, 10)
    attempt_submit(annotator=annotator, attempt=second)
    Membership.objects.filter(user=annotator).update(qualified_at=None)
    # Now 4 unseen, 17 seen without their answer shown, 3 retired: the third takes the 4 and 6 of the 17.
    third = attempt_start(annotator=annotator, project=project)
    third_gold = set(third.items.values_list("gold_id", flat=True))
    assert not third_gold & {i.gold_id for i in wrong}, "an item whose answer was shown came back"
    assert len(third_gold - first_gold - second_gold) == 4


def test_when_only_retired_items_are_left_the_retry_says_to_ask_the_pm(project, annotator):
    project.qualification_cooldown_minutes = 0
    project.save()
    first = attempt_start(annotator=annotator, project=project)
    _answer(first, 15)
    attempt_submit(annotator=annotator, attempt=first)
    attempt_answers_shown(attempt=first, items=list(first.items.filter(correct=False)))
    with pytest.raises(ClipwiseError, match="19 gold pairs you have not seen the answers to; the test needs 20"):
        attempt_start(annotator=annotator, project=project)


def test_the_result_page_retires_the_items_it_shows(project, annotator):
    project.qualification_cooldown_minutes = 0
    project.save()
    attempt = attempt_start(annotator=annotator, project=project)
    _answer(attempt, 18)
    attempt_submit(annotator=annotator, attempt=attempt)
    client = Client()
    client.force_login(annotator)
    page = client.get(f"/projects/{project.pk}/qualification/{attempt.pk}/result")
    assert page.status_code == 200
    shown = attempt.items.filter(answer_shown_at__isnull=False)
    assert set(shown.values_list("pk", flat=True)) == set(
        attempt.items.filter(correct=False).values_list("pk", flat=True)
    )
    assert shown.count() == 2


def test_answer_api_scores_nothing_until_submit(project, annotator):
    client = Client()
    client.force_login(annotator)
    attempt = attempt_start(annotator=annotator, project=project)
    item = item_next(annotator=annotator, attempt=attempt).item
    r = client.post(
        f"/api/v1/qualification/items/{item.token}/answer",
        {"choice": "left", "decision_ms": 800},
        content_type="application/json",
    )
    assert r.status_code == 200 and r.json() == {"answered": 1, "total": 20}
    item.refresh_from_db()
    assert item.correct is None and item.choice in ("a", "b")


def test_sign_up_link_creates_an_annotator_who_must_qualify_first(project):
    invitation = invitation_create(project=project, max_uses=1)
    client = Client()
    r = client.post(
        f"/join/{invitation.token}/", {"username": "newbie", "password": "long-pass-99x", "password2": "long-pass-99x"}
    )
    assert r.status_code == 302 and r["Location"] == f"/projects/{project.pk}/work/"
    membership = Membership.objects.get(user__username="newbie")
    assert membership.project == project and membership.qualified_at is None
    assert membership.user.groups.filter(name="annotator").exists()
    refused = client.post(f"/api/v1/projects/{project.pk}/next-pair")
    assert refused.status_code == 403 and refused.json()["code"] == "not_qualified"
    assert "qualification test" in refused.json()["detail"]
    again = Client().post(
        f"/join/{invitation.token}/", {"username": "second", "password": "long-pass-99x", "password2": "long-pass-99x"}
    )
    assert again.status_code == 404 and b"used already" in again.content


def test_sign_up_errors_say_what_to_fix(project):
    invitation = invitation_create(project=project)
    make_user("taken")
    r = Client().post(
        f"/join/{invitation.token}/", {"username": "taken", "password": "long-pass-99x", "password2": "long-pass-99x"}
    )
    assert b"is taken" in r.content
    r = Client().post(
        f"/join/{invitation.token}/", {"username": "fresh", "password": "long-pass-99x", "password2": "different-1"}
    )
    assert b"passwords differ" in r.content
    r = Client().post(f"/join/{invitation.token}/", {"username": "fresh", "password": "short", "password2": "short"})
    assert b"too short" in r.content
    assert not Membership.objects.filter(user__username="fresh").exists()
