"""The gold pool page: a PM makes gold pairs from two rendered clips, sees the pool check, retires pairs; nobody else gets in."""

import threading

import numpy as np
import pytest
from django.db import connection
from django.test import Client

from annotation.access.roles import ANNOTATOR, PROJECT_MANAGER
from annotation.labeling.leasing import pair_next_for
from annotation.models import Assignment, Clip, Membership, Pair
from qualification.honeypots import pairs_sample_with_honeypots
from qualification.models import GoldPair
from qualification.services import attempt_start, gold_pair_create, item_next

from factories import make_project, make_qualified, make_ready_segments, make_user

pytestmark = pytest.mark.django_db


def _clip(segment) -> int:
    return Clip.objects.get(segment=segment).pk


def _pm_client() -> Client:
    client = Client()
    client.force_login(make_user("pm", role=PROJECT_MANAGER))
    return client


def _post_new(client, project, left_segment, right_segment, **fields):
    data = {"left": _clip(left_segment), "right": _clip(right_segment), "better": "left", "use": "qualification",
            "explanation": "The left clip runs forward; the right one flails.", **fields}  # fmt: skip
    return client.post(f"/projects/{project.pk}/gold/", data)


def test_a_pm_makes_a_gold_pair_from_two_clips_and_sees_it_in_its_pool():
    project = make_project(qualification_size=2)
    segs = make_ready_segments(project, 4)
    client = _pm_client()
    page = client.get(f"/projects/{project.pk}/gold/")
    html = page.content.decode()
    assert page.status_code == 200
    assert f'<option value="{_clip(segs[0])}">Clip {_clip(segs[0])} ·' in html, "every rendered clip is offered"
    assert 'data-pool="qualification" data-pool-ok="no"' in html and "0 pairs; 6 are needed" in html

    response = _post_new(client, project, segs[1], segs[0], better="right", use="honeypot")
    assert response.status_code == 302
    gold = GoldPair.objects.get(pair__project=project)
    assert (gold.pair.segment_a, gold.pair.segment_b, gold.correct, gold.use) == (segs[1], segs[0], "b", "honeypot")
    assert gold.created_by.username == "pm"
    html = client.get(response["Location"]).content.decode()
    assert "is in the honeypot during work pool" in html
    assert f'data-gold="{gold.pk}" data-gold-state="active"' in html
    assert f'<option value="{_clip(segs[0])}">' not in html, "a clip used up is no longer offered"


def test_a_clip_in_a_gold_pair_already_is_refused_beside_its_field_and_nothing_is_written():
    project = make_project()
    segs = make_ready_segments(project, 4)
    client = _pm_client()
    gold_pair_create(project=project, segment_a=segs[0], segment_b=segs[1], correct="a", explanation="x")
    response = _post_new(client, project, segs[2], segs[1])
    assert response.status_code == 400
    html = response.content.decode()
    start = html.index('data-field="right"')
    assert "already in 1 gold pair, the project&#x27;s limit" in html[start : start + 3000]
    assert GoldPair.objects.filter(pair__project=project).count() == 1

    # With the project allowing two uses per clip, the service's own check names the problem.
    assert client.post(f"/projects/{project.pk}/gold/settings", {"gold_clip_reuse": "2"}).status_code == 302
    assert _post_new(client, project, segs[2], segs[1]).status_code == 302
    response = _post_new(client, project, segs[3], segs[1])
    assert response.status_code == 400
    assert "already in 2 gold pairs, the project&#x27;s limit" in response.content.decode()
    assert GoldPair.objects.filter(pair__project=project).count() == 2


@pytest.mark.parametrize(
    ("fields", "field", "message"),
    [
        ({"better": ""}, "better", "Say which clip is better"),
        ({"explanation": "  "}, "explanation", "Write a one-line explanation"),
        ({"use": "both"}, "use", "Select a valid choice"),
        ({"right": "same"}, "right", "Pick two different clips"),
        ({"left": "999999"}, "left", "Clip 999999 is not a rendered clip of this project"),
        ({"left": "abc"}, "left", "Choose a clip from the list"),
    ],
)
def test_bad_input_is_a_400_with_the_problem_beside_its_field(fields, field, message):
    project = make_project()
    segs = make_ready_segments(project, 2)
    client = _pm_client()
    if fields.get("right") == "same":
        fields = {"right": _clip(segs[0])}
    response = _post_new(client, project, segs[0], segs[1], **fields)
    assert response.status_code == 400
    html = response.content.decode()
    start = html.index(f'data-field="{field}"')
    assert message in html[start : start + 3000]
    assert not GoldPair.objects.filter(pair__project=project).exists()


def test_another_projects_clip_is_refused():
    project, other = make_project(), make_project()
    segs = make_ready_segments(project, 1)
    theirs = make_ready_segments(other, 1)
    response = _post_new(_pm_client(), project, segs[0], theirs[0])
    assert response.status_code == 400 and not GoldPair.objects.exists()


def test_annotators_get_a_403_and_visitors_the_login_page_for_every_gold_page_action():
    project = make_project()
    segs = make_ready_segments(project, 2)
    gold = gold_pair_create(project=project, segment_a=segs[0], segment_b=segs[1], correct="a", explanation="x")
    annotator = make_user("ann", role=ANNOTATOR)
    Membership.objects.create(project=project, user=annotator)
    client = Client()
    client.force_login(annotator)
    urls = [f"/projects/{project.pk}/gold/", f"/projects/{project.pk}/gold/settings",
            f"/projects/{project.pk}/gold/{gold.pk}/retire"]  # fmt: skip
    assert client.get(urls[0]).status_code == 403
    for url in urls:
        assert client.post(url, {"gold_clip_reuse": "5"}).status_code == 403
        assert Client().post(url).status_code == 302
    gold.refresh_from_db()
    assert gold.active and gold.retired_at is None


def test_a_retired_gold_pair_is_never_served_again_and_its_history_stays():
    project = make_project(qualification_size=2, honeypot_rate=0.5, overlap_fraction=0.0, votes_per_pair=1)
    segs = make_ready_segments(project, 14)
    golds = [
        gold_pair_create(
            project=project,
            segment_a=segs[2 * i],
            segment_b=segs[2 * i + 1],
            correct="a",
            explanation=f"gold {i}",
            use="qualification" if i < 3 else "honeypot",
        )  # fmt: skip
        for i in range(4)
    ]
    honeypot_gold = golds[3]
    pairs_sample_with_honeypots(project=project, n=4, rng=np.random.default_rng(0))
    assert Pair.objects.filter(honeypot__gold=honeypot_gold, state=Pair.State.OPEN).exists()
    # An annotator mid-test: the first item is on screen, the second not served yet.
    taker = make_user("taker", role=ANNOTATOR)
    Membership.objects.create(project=project, user=taker)
    attempt = attempt_start(annotator=taker, project=project, rng=np.random.default_rng(1))
    shown = item_next(annotator=taker, attempt=attempt).item
    waiting = attempt.items.exclude(pk=shown.pk).get()
    retired_id = waiting.gold_id
    spare = ({g.pk for g in golds[:3]} - {shown.gold_id, retired_id}).pop()

    client = _pm_client()
    response = client.post(f"/projects/{project.pk}/gold/{retired_id}/retire")
    assert response.status_code == 302
    html = client.get(response["Location"]).content.decode()
    assert "is retired: it is never served again" in html and "1 item(s) replaced" in html
    assert f'data-gold="{retired_id}" data-gold-state="retired"' in html, "listed under Retired, with its history"
    retired = GoldPair.objects.get(pk=retired_id)
    assert not retired.active and retired.retired_at and retired.retired_by.username == "pm"
    waiting.refresh_from_db()
    assert waiting.gold_id == spare, "the unserved item got the pool's other pair"
    shown.refresh_from_db()
    assert shown.gold_id != retired_id
    # A new test never draws it.
    other = make_user("other", role=ANNOTATOR)
    Membership.objects.create(project=project, user=other)
    fresh = attempt_start(annotator=other, project=project)
    assert retired_id not in set(fresh.items.values_list("gold_id", flat=True))

    # A honeypot gold pair retired: its open honeypot pairs are closed, so nobody is leased one.
    client.post(f"/projects/{project.pk}/gold/{honeypot_gold.pk}/retire")
    assert not Pair.objects.filter(honeypot__gold=honeypot_gold, state=Pair.State.OPEN).exists()
    worker = make_user("worker", role=ANNOTATOR)
    make_qualified(worker, project)
    served = []
    while (lease := pair_next_for(annotator=worker, project=project)) is not None and len(served) < 20:
        served.append(lease.pair_id)
        Assignment.objects.filter(pk=lease.assignment_id).update(state=Assignment.State.EXPIRED)  # next, unanswered
    assert served, "the production pairs are still served"
    assert not Pair.objects.filter(pk__in=served, honeypot__gold=honeypot_gold).exists()
    # Retiring again changes nothing.
    again = client.post(f"/projects/{project.pk}/gold/{honeypot_gold.pk}/retire")
    assert "was retired already" in client.get(again["Location"]).content.decode()


def test_a_test_item_is_dropped_when_the_pool_has_no_other_pair_and_the_test_is_one_shorter():
    project = make_project(qualification_size=2)
    segs = make_ready_segments(project, 4)
    for i in range(2):
        gold_pair_create(project=project, segment_a=segs[2 * i], segment_b=segs[2 * i + 1], correct="a",
                         explanation="x")  # fmt: skip
    taker = make_user("taker", role=ANNOTATOR)
    Membership.objects.create(project=project, user=taker)
    attempt = attempt_start(annotator=taker, project=project)
    first = item_next(annotator=taker, attempt=attempt).item
    second = attempt.items.exclude(pk=first.pk).get()
    _pm_client().post(f"/projects/{project.pk}/gold/{second.gold_id}/retire")
    attempt.refresh_from_db()
    assert attempt.total == 1 and list(attempt.items.values_list("position", flat=True)) == [first.position]


@pytest.mark.django_db(transaction=True)
def test_two_pms_racing_for_the_last_use_of_a_clip_make_one_gold_pair():
    assert connection.vendor == "postgresql"
    project = make_project()
    segs = make_ready_segments(project, 3)
    pms = [make_user(f"pm{i}", role=PROJECT_MANAGER) for i in range(2)]
    barrier = threading.Barrier(2)
    codes: list[int] = []

    def make(pm, other):
        client = Client()
        client.force_login(pm)
        barrier.wait()
        codes.append(_post_new(client, project, segs[0], other).status_code)
        connection.close()

    threads = [threading.Thread(target=make, args=(pm, seg)) for pm, seg in zip(pms, segs[1:], strict=True)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(codes) == [302, 400]
    assert GoldPair.objects.filter(pair__project=project).count() == 1
    assert Pair.objects.filter(project=project, kind=Pair.Kind.GOLD).count() == 1
