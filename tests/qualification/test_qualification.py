"""The qualification test: drawn from gold pairs, scored on the server, strict pass mark, retries."""

import json
import re
from datetime import timedelta

import pytest
from django.test import Client
from django.utils import timezone

from annotation.access.invitations import invitation_create
from annotation.core.errors import ClipwiseError, Conflict, NotAllowed
from annotation.models import Membership
from qualification.models import GoldPair, QualificationAttempt
from qualification.services import attempt_start, attempt_submit, gold_pair_create, item_answer, qualification_status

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


def _answer(attempt, n_right: int) -> None:
    """Answer the first n_right items right and the rest wrong, in screen terms."""
    for k, item in enumerate(attempt.items.select_related("gold")):
        right = item.gold.correct
        if k >= n_right:
            right = "b" if right != "b" else "a"
        screen = right if right == "equal" else ("left" if (right == "a") == item.left_is_a else "right")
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
    first = attempt.items.first()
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


def test_the_test_page_carries_no_answer_or_gold_flag(project, annotator):
    client = Client()
    client.force_login(annotator)
    r = client.post(f"/projects/{project.pk}/qualification/")
    assert r.status_code == 302
    page = client.get(r["Location"])
    html = page.content.decode()
    attempt = QualificationAttempt.objects.get()
    items = json.loads(
        re.search(r'<script id="qualification-items" type="application/json">(.*?)</script>', html, re.S).group(1)
    )
    assert len(items) == 20
    assert all(set(i) <= {"token", "position", "left", "right", "fps", "duration_s", "answered"} for i in items)
    lowered = html.lower()
    for word in ("gold", "correct", "explanation", "honeypot"):
        assert word not in lowered, f"the test page mentions {word!r}"
    for gold in GoldPair.objects.filter(pk__in=attempt.items.values("gold")):
        assert gold.explanation not in html
    # Screen order is randomised per presentation: not all items show A on the left.
    orders = set(attempt.items.values_list("left_is_a", flat=True))
    assert orders == {True, False}
    # Media URLs are opaque: the clip token only, no segment, pair or trajectory ids.
    for i in items:
        for side in ("left", "right"):
            assert re.fullmatch(
                r"/media/clips/[0-9a-f]{2}/[0-9a-f]{32}/\w+\.\w+|/media/test-placeholders/clip\.bin", i[side]["video"]
            )


def test_answer_api_scores_nothing_until_submit(project, annotator):
    client = Client()
    client.force_login(annotator)
    attempt = attempt_start(annotator=annotator, project=project)
    item = attempt.items.first()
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
