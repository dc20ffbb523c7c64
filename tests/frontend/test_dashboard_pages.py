"""The PM dashboard: who may open it, every figure recomputed here from the raw rows, the actions and the links."""

import re
import statistics
from collections import Counter, defaultdict
from decimal import Decimal
from html.parser import HTMLParser

import krippendorff
import numpy as np
import pytest
from django.core.cache import cache
from django.test import Client
from quality_fixtures import build_quality_project

from annotation.access.roles import ANNOTATOR, PROJECT_MANAGER
from annotation.models import Clip, Judgement, Membership, Pair, Preference, Project, QualitySnapshot
from annotation.quality import snapshot as quality_snapshot
from config.celery import TASK_PROJECT_QUALITY_REFRESH
from config.celery import app as celery_app
from qualification.models import Honeypot, QualificationAttempt

from factories import make_project, make_user, quality_computed

pytestmark = pytest.mark.django_db

WORK = (Pair.Kind.PRODUCTION, Pair.Kind.OVERLAP, Pair.Kind.HONEYPOT)


class Cells(HTMLParser):
    """Text of every element carrying data-col (per annotator row), data-stat, data-kind and of chart titles."""

    def __init__(self):
        super().__init__()
        self.rows: dict[str, dict[str, str]] = defaultdict(dict)
        self.stats: dict[str, str] = {}
        self.titles: dict[str, list[str]] = defaultdict(list)
        self._open: list[tuple[str, str, str, int]] = []  # (kind, key, row, depth)
        self._depth = 0
        self._row = None
        self._chart = None
        self._text: dict[int, list[str]] = defaultdict(list)

    VOID = {"br", "input", "img", "meta", "link", "hr", "wbr", "source", "col"}

    def handle_starttag(self, tag, attrs):
        if tag in self.VOID:
            self.handle_data(" ")
            return
        a = dict(attrs)
        self._depth += 1
        if tag == "tr" and "data-annotator" in a:
            self._row = a["data-annotator"]
        if "data-chart" in a:
            self._chart = a["data-chart"]
        for kind, attr in (("col", "data-col"), ("stat", "data-stat")):
            if attr in a:
                self._open.append((kind, a[attr], self._row, self._depth))
        if tag == "title" and self._chart:
            self._open.append(("title", self._chart, None, self._depth))

    def handle_endtag(self, tag):
        if tag in self.VOID:
            return
        for item in [o for o in self._open if o[3] == self._depth]:
            kind, key, row, depth = item
            text = " ".join("".join(self._text.pop(depth, [])).split())
            if kind == "col":
                self.rows[row][key] = text
            elif kind == "stat":
                self.stats[key] = text
            else:
                self.titles[key].append(text)
            self._open.remove(item)
        if tag == "tr":
            self._row = None
        if tag == "section":
            self._chart = None
        self._depth -= 1

    def handle_data(self, data):
        for _, _, _, depth in self._open:
            self._text[depth].append(data)


def _parse(response) -> Cells:
    cells = Cells()
    cells.feed(response.content.decode())
    return cells


def _pct(value: float | None) -> str:
    return "—" if value is None else f"{value * 100:.0f}%"


@pytest.fixture
def seeded():
    """Six simulated annotators (one random, one fast and left-leaning) over three days, plus test attempts and clips."""
    specs = [
        {"username": "ann", "accuracy": 0.95},
        {"username": "bea", "accuracy": 0.9},
        {"username": "cal", "accuracy": 0.9, "cant_tell": 0.1},
        {"username": "dan", "accuracy": 0.85},
        {"username": "eve", "accuracy": 0.9, "left_bias": 0.6, "decision_ms": lambda rng: int(rng.integers(400, 2000))},
        {"username": "rnd", "accuracy": None},
    ]
    qp = build_quality_project(
        seed=21, n_pairs=60, specs=specs, n_segments=30, spread_days=3, pm_username="boss",
        project_fields={"overlap_votes": 5, "overlap_fraction": 0.25, "alpha_target": 0.7},
    )  # fmt: skip
    project = qp.project
    clip = Clip.objects.filter(segment__project=project).order_by("id").last()
    Clip.objects.filter(pk=clip.pk).update(status=Clip.Status.FAILED, error="EGL context lost")
    for i, (user, passed) in enumerate(
        ((qp.annotators[0].user, True), (qp.annotators[1].user, False), (qp.annotators[1].user, True))
    ):
        from django.utils import timezone

        QualificationAttempt.objects.create(
            project=project, annotator=user, number=i + 1, total=20, submitted_at=timezone.now(), passed=passed,
            correct_count=20 if passed else 15, accuracy=1.0 if passed else 0.75,
        )  # fmt: skip
    quality_computed(project)
    return qp


def test_only_project_managers_get_in(seeded, client):
    url = f"/projects/{seeded.project.pk}/dashboard/"
    response = client.get(url)
    assert response.status_code == 302 and response.url.startswith("/accounts/login/")
    client.force_login(seeded.annotators[0].user)
    assert client.get(url).status_code == 403
    membership = Membership.objects.get(project=seeded.project, user=seeded.annotators[1].user)
    response = client.post(f"{url}members/{membership.pk}", {"action": "remove"})
    assert response.status_code == 403
    assert client.post(f"{url}settings", {"price_per_comparison": "9"}).status_code == 403
    membership.refresh_from_db()
    assert membership.status == Membership.Status.ACTIVE
    client.force_login(seeded.pm)  # "project manager" group, not staff
    assert client.get(url).status_code == 200
    client.force_login(make_user("staffer", is_staff=True))
    assert client.get(url).status_code == 200


def test_every_figure_matches_an_independent_computation(seeded, client):
    project = seeded.project
    client.force_login(seeded.pm)
    response = client.get(f"/projects/{project.pk}/dashboard/")
    assert response.status_code == 200
    page = _parse(response)
    html = response.content.decode()

    # Progress, straight from the rows.
    pairs = list(Pair.objects.filter(project=project, kind__in=WORK))
    complete = sum(p.state == "complete" for p in pairs)
    outstanding = sum(p.required_votes - p.votes for p in pairs if p.state == "open")
    judgements = list(
        Judgement.objects.filter(pair__project=project)
        .select_related("pair__segment_a__clip")
        .order_by("created_at", "id")
    )
    assert page.stats["pairs"].startswith(f"{complete} / {len(pairs)}")
    assert page.stats["outstanding"].startswith(str(outstanding))
    assert page.stats["judgements"].startswith(str(len(judgements)))
    clips = Counter(Clip.objects.filter(segment__project=project).values_list("status", flat=True))
    assert (
        page.stats["clips"].startswith(f"{clips['ready']} / {sum(clips.values())}")
        and "1 failed" in page.stats["clips"]
    )
    # Qualification pass rate: 2 of 3 submitted attempts.
    assert page.stats["qualification"].startswith("67%") and "2 of 3" in page.stats["qualification"]
    # Cost at 0.05 per comparison.
    spent = Decimal("0.05") * len(judgements)
    assert page.stats["cost"].startswith(f"{spent:,.2f}")
    assert f"{Decimal('0.05') * (len(judgements) + outstanding):,.2f}" in page.stats["cost"]

    # Alpha on the overlap set: the coders x units matrix built here, fed to the package's other entry point.
    users = sorted({j.annotator_id for j in judgements})
    overlap = sorted({j.pair_id for j in judgements if j.pair.kind == "overlap"})
    matrix = np.full((len(users), len(overlap)), np.nan)
    for j in judgements:
        if j.pair.kind == "overlap" and j.choice != "cant_tell":
            matrix[users.index(j.annotator_id), overlap.index(j.pair_id)] = {"a": 1, "b": 2, "equal": 3}[j.choice]
    alpha = krippendorff.alpha(reliability_data=matrix, level_of_measurement="nominal")
    assert page.stats["alpha"].startswith(f"{alpha:.3f}")
    lo, hi = (float(x) for x in re.search(r"95% (-?[\d.]+)–(-?[\d.]+)", page.stats["alpha"]).groups())
    assert lo <= round(alpha, 2) <= hi

    # Per annotator.
    gold_of = {
        hp.pair_id: hp.gold.correct for hp in Honeypot.objects.filter(pair__project=project).select_related("gold")
    }
    by_pair = defaultdict(list)
    for j in judgements:
        if j.pair.kind in ("production", "overlap") and j.pair.state == "complete" and j.choice != "cant_tell":
            by_pair[j.pair_id].append(j)
    for sim in seeded.annotators:
        mine = [j for j in judgements if j.annotator_id == sim.user.pk]
        row = page.rows[sim.user.username]
        assert row["judgements"] == str(len(mine))
        assert row["median"] == f"{statistics.median(j.decision_ms for j in mine) / 1000:.1f} s"
        assert row["too_fast"] == _pct(
            sum(j.decision_ms < j.pair.segment_a.clip.duration_s * 1000 for j in mine) / len(mine)
        )
        sided = [j for j in mine if j.choice in ("a", "b")]
        left = sum((j.choice == "a") == j.left_is_a for j in sided)
        assert row["left"] == _pct(left / len(sided))
        assert row["equal"] == _pct(sum(j.choice == "equal" for j in mine) / len(mine))
        assert row["cant_tell"] == _pct(sum(j.choice == "cant_tell" for j in mine) / len(mine))
        pots = [j for j in mine if j.pair_id in gold_of]
        right = sum(j.choice == gold_of[j.pair_id] for j in pots)
        assert row["honeypot"] == (f"{_pct(right / len(pots))} {right} of {len(pots)}" if pots else "—")
        agreed = compared = 0
        for j in mine:
            if j.pair_id not in by_pair or j.choice == "cant_tell":
                continue
            others = Counter(o.choice for o in by_pair[j.pair_id] if o.pk != j.pk).most_common()
            if others and (len(others) == 1 or others[0][1] > others[1][1]):
                compared += 1
                agreed += others[0][0] == j.choice
        assert row["agreement"] == _pct(agreed / compared)
        rest = np.delete(matrix, users.index(sim.user.pk), axis=0)
        without = krippendorff.alpha(reliability_data=rest, level_of_measurement="nominal", value_domain=[1, 2, 3])
        assert row["alpha_without"].startswith(f"{without:.3f}")
        # Working time: gaps between consecutive answers, a gap over 10 minutes replaced by that answer's decision time.
        seconds = mine[0].decision_ms / 1000
        for before, after in zip(mine, mine[1:], strict=False):
            gap = (after.created_at - before.created_at).total_seconds()
            seconds += after.decision_ms / 1000 if gap > 600 else gap
        assert row["per_hour"] == f"{len(mine) / (seconds / 3600):,.0f}"
    # The random annotator is the one flagged for agreement.
    assert "low agreement" in page.rows["rnd"]["flags"]
    # Screen order is random per lease (secrets), so which pairs a left-leaning answer lands on
    # varies between runs; the 95% annotator is never flagged, the 85-90% ones only by chance.
    assert "low agreement" not in page.rows["ann"]["flags"]

    # Answers chart: counts per choice, from the rows.
    choices = Counter(j.choice for j in judgements)
    titles = " | ".join(page.titles["choices"])
    for name, key in (("A better", "a"), ("B better", "b"), ("About equal", "equal"), ("Can't tell", "cant_tell")):
        assert f"{name}: {choices[key]:,} (" in titles
    # Throughput: one bar per hour of the span (3 days: hourly), adding up to every judgement.
    bars = [t for t in page.titles["throughput"] if t.endswith("judgements")]
    assert sum(int(t.rsplit(": ", 1)[1].split()[0].replace(",", "")) for t in bars) == len(judgements)
    first, last = judgements[0].created_at, judgements[-1].created_at
    hours = (
        int(
            (
                last.replace(minute=0, second=0, microsecond=0) - first.replace(minute=0, second=0, microsecond=0)
            ).total_seconds()
            // 3600
        )
        + 1
    )
    assert len(bars) == hours
    # Majority vote against Dawid-Skene: compared on the complete pairs not closed as incomparable.
    incomparable = set(
        Preference.objects.filter(pair__project=project, outcome="incomparable").values_list("pair_id", flat=True)
    )
    compared_pairs = [p for p in by_pair if p not in incomparable]
    methods = QualitySnapshot.objects.get(project=project).data["methods"]
    assert methods["compared"] == len(compared_pairs)
    assert methods["same"] + methods["differ"] == len(compared_pairs)
    assert f"{methods['differ']}</strong> labels differ" in html
    # How often the labels are wrong, and the reward-model noise that matches it, with a link to the runs form.
    error = methods["label_error"]
    assert error["pairs"] == Preference.objects.filter(pair__project=project, outcome__in=["a", "b"]).count()
    assert f"<strong data-label-error>{100 * error['error']:.1f}%</strong> of the {error['pairs']:,} A/B labels" in html
    assert f'#start">preference noise {error["suggested_noise"]}</a>' in html
    # The table links into the admin for the raw records.
    assert f"annotator__id__exact={seeded.annotators[0].user.pk}" in html


def test_the_callout_says_plainly_when_alpha_is_below_target(seeded, client):
    client.force_login(seeded.pm)
    url = f"/projects/{seeded.project.pk}/dashboard/"
    Project.objects.filter(pk=seeded.project.pk).update(alpha_target=0.99)
    html = client.get(url).content.decode()
    assert 'data-alpha-status="below"' in html and "Agreement is below the target" in html
    assert "Look at the flagged annotators" in html and "rnd" in html.split("Look at the flagged annotators")[1][:400]
    Project.objects.filter(pk=seeded.project.pk).update(alpha_target=-0.5)
    html = client.get(url).content.decode()
    assert 'data-alpha-status="ok"' in html and "Agreement meets the target" in html


def test_an_empty_project_renders_and_says_what_is_missing(client):
    project = make_project()
    client.force_login(make_user("pm-empty", role=PROJECT_MANAGER))
    response = client.get(f"/projects/{project.pk}/dashboard/")
    # Before the quality worker's first snapshot: the page says so and waits for it, computing nothing.
    html = response.content.decode()
    assert response.status_code == 200 and 'data-snapshot-status="pending"' in html
    assert "0 judgements so far; their figures are being computed." in html and not QualitySnapshot.objects.exists()
    assert client.get(f"/projects/{project.pk}/dashboard/snapshot.json").json() == {
        "computed_at": None,
        "judgement_count": None,
    }
    snapshot = quality_computed(project)
    assert client.get(f"/projects/{project.pk}/dashboard/snapshot.json").json() == {
        "computed_at": snapshot.computed_at.isoformat(),
        "judgement_count": 0,
    }
    response = client.get(f"/projects/{project.pk}/dashboard/")
    assert response.status_code == 200
    html = response.content.decode()
    assert 'data-alpha-status="none"' in html and "No judgements yet." in html
    assert "Nobody is admitted to this project yet." in html


def test_pause_resume_and_remove_from_the_dashboard_with_csrf(seeded):
    client = Client(enforce_csrf_checks=True)
    client.force_login(seeded.pm)
    url = f"/projects/{seeded.project.pk}/dashboard/"
    membership = Membership.objects.get(project=seeded.project, user__username="rnd")
    action = f"{url}members/{membership.pk}"
    assert client.post(action, {"action": "pause"}).status_code == 403  # no CSRF token
    html = client.get(url).content.decode()
    token = re.search(r'name="csrfmiddlewaretoken" value="([^"]+)"', html).group(1)
    assert f'action="{action}"' in html
    response = client.post(action, {"action": "pause", "csrfmiddlewaretoken": token})
    assert response.status_code == 302
    membership.refresh_from_db()
    assert membership.status == "paused" and membership.status_reason == "Paused by boss on the dashboard"
    client.post(action, {"action": "resume", "csrfmiddlewaretoken": token})
    membership.refresh_from_db()
    assert (membership.status, membership.status_reason) == ("active", "")
    client.post(action, {"action": "remove", "csrfmiddlewaretoken": token})
    membership.refresh_from_db()
    assert membership.status == "removed"
    page = client.get(url)
    assert "rnd removed from the project." in page.content.decode()
    other = make_project()
    elsewhere = Membership.objects.create(project=other, user=make_user("x-annotator", role=ANNOTATOR))
    assert (
        client.post(f"{url}members/{elsewhere.pk}", {"action": "pause", "csrfmiddlewaretoken": token}).status_code
        == 404
    )


def test_the_pm_sets_the_price_and_the_method_inline(seeded, client):
    client.force_login(seeded.pm)
    url = f"/projects/{seeded.project.pk}/dashboard/"
    response = client.post(
        f"{url}settings", {"price_per_comparison": "0.12", "aggregation_method": "dawid_skene"}, follow=True
    )
    project = Project.objects.get(pk=seeded.project.pk)
    assert project.price_per_comparison == Decimal("0.1200") and project.aggregation_method == "dawid_skene"
    n = Judgement.objects.filter(pair__project=project).count()
    assert _parse(response).stats["cost"].startswith(f"{Decimal('0.12') * n:,.2f}")
    assert "The quality worker is rewriting the preferences by Dawid-Skene" in response.content.decode()
    # The request did not rewrite them (at 600,000 pairs that takes half a minute); the refresh does.
    assert set(Preference.objects.filter(pair__project=project).values_list("method", flat=True)) == {"majority"}
    quality_snapshot.quality_snapshot_refresh(project=project)
    assert set(Preference.objects.filter(pair__project=project).values_list("method", flat=True)) == {"dawid_skene"}
    response = client.post(f"{url}settings", {"price_per_comparison": "cheap"}, follow=True)
    assert "Enter the price per comparison as a number" in response.content.decode()
    assert Project.objects.get(pk=project.pk).price_per_comparison == Decimal("0.1200")


def test_recompute_now_queues_a_refresh_to_start_at_once(seeded, client, monkeypatch):
    sent = []
    monkeypatch.setattr(celery_app, "send_task", lambda name, **kw: sent.append((name, kw["args"], kw["countdown"])))
    cache.delete(f"quality-refresh-now:{seeded.project.pk}")
    monkeypatch.setattr(quality_snapshot, "_refresh_seen", {})
    client.force_login(seeded.pm)
    url = f"/projects/{seeded.project.pk}/dashboard/"
    before = QualitySnapshot.objects.get(project=seeded.project)
    html = client.post(f"{url}refresh", follow=True).content.decode()
    took = f"{before.compute_ms / 1000:,.1f} s"
    assert (
        f"A refresh of the figures is queued (the last one took {took}); this page shows them when it is done." in html
    )
    assert sent == [(TASK_PROJECT_QUALITY_REFRESH, (seeded.project.pk,), 0)]
    assert QualitySnapshot.objects.get(project=seeded.project).computed_at == before.computed_at  # not in the request
    html = client.post(f"{url}refresh", follow=True).content.decode()
    assert "A refresh of the figures is already queued" in html and len(sent) == 1
    cache.delete(f"quality-refresh-now:{seeded.project.pk}")


def test_admin_links_open_for_a_superuser(seeded, client):
    client.force_login(make_user("root", is_staff=True, is_superuser=True))
    html = client.get(f"/projects/{seeded.project.pk}/dashboard/").content.decode()
    links = sorted(set(re.findall(r'href="(/admin/[^"]+)"', html)))
    assert len(links) >= 10
    for link in links:
        response = client.get(link.replace("&amp;", "&"))
        assert response.status_code == 200, link
        assert "?e=1" not in response.get("Location", ""), link


def test_home_and_project_pages_link_to_the_dashboard(seeded, client):
    client.force_login(make_user("staff-pm", is_staff=True, role=PROJECT_MANAGER))
    dashboard = f"/projects/{seeded.project.pk}/dashboard/"
    assert dashboard in client.get("/").content.decode()
    assert dashboard in client.get(f"/projects/{seeded.project.pk}/").content.decode()
