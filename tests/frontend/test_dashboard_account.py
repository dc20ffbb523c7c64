"""The dashboard tells one story: who failed the test, what people cost in which currency, what alpha and Dawid-Skene mean."""

from decimal import Decimal

import pytest
from django.utils import timezone
from quality_fixtures import build_quality_project

from annotation.models import Judgement, Membership, Project
from frontend.presenters.dashboard import quality_account
from qualification.models import QualificationAttempt
from reward_models.models import SyntheticAnnotator

from factories import make_project, quality_computed

pytestmark = pytest.mark.django_db


@pytest.fixture
def small():
    specs = [
        {"username": "ann", "accuracy": 0.95},
        {"username": "bea", "accuracy": 0.9},
        {"username": "cal", "accuracy": 0.9},
    ]
    qp = build_quality_project(
        seed=4, n_pairs=24, specs=specs, n_segments=16, spread_days=1, pm_username="boss",
        project_fields={"overlap_votes": 3, "overlap_fraction": 0.25, "price_per_comparison": Decimal("0.10")},
    )  # fmt: skip
    quality_computed(qp.project)
    return qp


def _row(html: str, username: str) -> str:
    start = html.index(f'data-annotator="{username}"')
    return html[start : html.index("</tr>", start)]


def test_an_annotator_who_failed_the_test_shows_as_failed_not_active(small, client):
    project, user = small.project, small.annotators[2].user
    Membership.objects.filter(project=project, user=user).update(qualified_at=None)
    QualificationAttempt.objects.create(
        project=project, annotator=user, number=1, total=20, submitted_at=timezone.now(), passed=False,
        correct_count=12, accuracy=0.6,
    )  # fmt: skip
    Membership.objects.filter(project=project, user=small.annotators[1].user).update(qualified_at=None)
    client.force_login(small.pm)
    html = client.get(f"/projects/{project.pk}/dashboard/").content.decode()
    assert "Failed the test" in _row(html, user.username) and ">Active<" not in _row(html, user.username)
    assert "Not qualified yet" in _row(html, small.annotators[1].user.username)
    assert ">Active<" in _row(html, small.annotators[0].user.username)


def test_cost_counts_only_peoples_judgements_and_names_the_currency(small, client):
    project = small.project
    bot = small.annotators[0].user
    SyntheticAnnotator.objects.create(user=bot, teacher=SyntheticAnnotator.Teacher.ORACLE)
    Project.objects.filter(pk=project.pk).update(currency="EUR")
    work = Judgement.objects.filter(pair__project=project).exclude(pair__kind="gold")
    people = work.exclude(annotator=bot).count()
    assert 0 < people < work.count()
    client.force_login(small.pm)
    html = client.get(f"/projects/{project.pk}/dashboard/").content.decode()
    assert f"{Decimal('0.10') * people:,.2f} <small>EUR</small>" in html
    assert f"spent on people's {people:,} judgements at 0.1000 EUR each" in html
    assert f"{work.count() - people:,} synthetic ones are free" in html


def test_the_page_says_what_alpha_and_dawid_skene_measure(small, client):
    client.force_login(small.pm)
    html = client.get(f"/projects/{small.project.pk}/dashboard/").content.decode()
    assert "measures how much annotators <em>agree with one another</em>" in html
    assert "estimates how often the <em>combined label</em> of a pair is wrong" in html


def test_a_low_alpha_beside_almost_no_labels_wrong_is_one_verdict_not_two():
    project = make_project(alpha_target=0.7)
    low = {"value": 0.36}
    methods = {"label_error": {"error": 0.0, "pairs": 200, "suggested_noise": 0.02}}
    assert quality_account(project=project, alpha=low, methods=methods)["state"] == "disagree_ds_optimistic"
    methods["label_error"]["error"] = 0.15
    assert quality_account(project=project, alpha=low, methods=methods)["state"] == "below"
    assert quality_account(project=project, alpha={"value": 0.8}, methods=methods)["state"] == "ok"
    assert quality_account(project=project, alpha={"value": None}, methods={})["state"] == "unknown"
