"""The overlap set: its share of sampled pairs, served first, and every overlap pair gets all its votes."""

import uuid

import numpy as np
import pytest

from annotation.access.roles import ANNOTATOR
from annotation.labeling.judging import judgement_submit
from annotation.labeling.leasing import pair_next_for
from annotation.labeling.pairs import pairs_sample
from annotation.models import Judgement, Pair, Preference, Project, Slot

from factories import make_project, make_qualified, make_ready_segments, make_user

pytestmark = pytest.mark.django_db


def test_defaults_are_15_percent_overlap_with_5_votes():
    project = Project(name="defaults")
    assert (project.overlap_fraction, project.overlap_votes, project.votes_per_pair) == (0.15, 5, 3)


def test_overlap_pairs_get_all_their_votes_first_and_count_as_a_preference():
    project = make_project()  # the defaults: 15% overlap, 5 votes each; 3 votes on production pairs
    make_ready_segments(project, 16)
    pairs = pairs_sample(project=project, n=20, rng=np.random.default_rng(0))
    overlap = [p for p in pairs if p.kind == Pair.Kind.OVERLAP]
    assert len(overlap) == round(20 * 0.15) == 3
    assert all(p.required_votes == 5 and Slot.objects.filter(pair=p).count() == 5 for p in overlap)
    assert all(p.required_votes == 3 for p in pairs if p.kind == Pair.Kind.PRODUCTION)

    users = []
    for i in range(6):
        user = make_user(f"ov{i}", role=ANNOTATOR)
        make_qualified(user, project)
        users.append(user)
    # Each annotator's first leases are overlap pairs (served before production work).
    first = pair_next_for(annotator=users[0], project=project)
    assert Pair.objects.get(pk=first.pair_id).kind == Pair.Kind.OVERLAP
    judgement_submit(
        annotator=users[0], assignment_token=first.token, choice="left" if first.left_is_a else "right",
        client_id=uuid.uuid4(), decision_ms=800,
    )  # fmt: skip

    for user in users:
        while (lease := pair_next_for(annotator=user, project=project)) is not None:
            judgement_submit(
                annotator=user, assignment_token=lease.token, choice="left" if lease.left_is_a else "right",
                client_id=uuid.uuid4(), decision_ms=800,
            )  # fmt: skip
    for pair in overlap:
        pair.refresh_from_db()
        assert pair.state == Pair.State.COMPLETE
        assert pair.votes == 5 == Judgement.objects.filter(pair=pair).values("annotator").distinct().count()
        pref = Preference.objects.get(pair=pair)
        assert (pref.outcome, pref.mu_a, pref.votes_a, pref.n_votes, pref.agreement) == ("a", 1.0, 5, 5, 1.0)
    # Production pairs closed at 3 votes each; nobody answered a pair twice.
    for pair in Pair.objects.filter(project=project, kind=Pair.Kind.PRODUCTION):
        assert pair.votes == 3 and pair.state == Pair.State.COMPLETE
    assert Judgement.objects.filter(pair__project=project).count() == 3 * 5 + 17 * 3


def test_an_overlap_pair_with_four_annotators_stays_open_for_the_fifth():
    project = make_project(overlap_fraction=1.0)
    make_ready_segments(project, 4)
    (pair,) = pairs_sample(project=project, n=1, rng=np.random.default_rng(1))
    assert pair.kind == Pair.Kind.OVERLAP
    for i in range(4):
        user = make_user(f"four{i}", role=ANNOTATOR)
        make_qualified(user, project)
        lease = pair_next_for(annotator=user, project=project)
        judgement_submit(
            annotator=user, assignment_token=lease.token, choice="equal", client_id=uuid.uuid4(), decision_ms=800
        )
    pair.refresh_from_db()
    assert (pair.votes, pair.state) == (4, Pair.State.OPEN)
    assert not Preference.objects.filter(pair=pair).exists()
    fifth = make_user("five", role=ANNOTATOR)
    make_qualified(fifth, project)
    lease = pair_next_for(annotator=fifth, project=project)
    assert lease.pair_id == pair.pk
    judgement_submit(
        annotator=fifth, assignment_token=lease.token, choice="equal", client_id=uuid.uuid4(), decision_ms=800
    )
    pair.refresh_from_db()
    assert (pair.votes, pair.state) == (5, Pair.State.COMPLETE)
    assert Preference.objects.get(pair=pair).outcome == "equal"
