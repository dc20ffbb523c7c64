"""Synthetic annotators: B-Pref teachers answer through leasing and the judgement service, in segment terms."""

import re
import uuid

import numpy as np
import pytest
from django.db import transaction
from django.test import Client

from annotation.access.roles import PROJECT_MANAGER
from annotation.core.errors import ClipwiseError
from annotation.labeling.judging import judgement_submit
from annotation.labeling.leasing import pair_next_for
from annotation.labeling.pairs import pairs_sample
from annotation.media.trajectories import trajectory_create_from_upload, trajectory_rollout
from annotation.models import Assignment, Judgement, Membership, Pair, Preference, Segment
from reward_models.ml import teachers
from reward_models.models import SyntheticAnnotator
from reward_models.selectors import segment_arrays, training_preferences
from reward_models.services.runs import run_start, usable_preference_count
from reward_models.services.synthetic import (
    SYNTHETIC_GROUP,
    synthetic_annotator_create,
    synthetic_label,
    synthetic_labeling_start,
)

from factories import (
    make_project,
    make_qualified,
    make_user,
    mark_clips_ready,
    npz_bytes,
    quality_computed,
    trajectory_arrays,
    wait_until,
)

pytestmark = pytest.mark.django_db


@pytest.fixture
def project():
    """HalfCheetah rollouts with true rewards (4 x 10 segments), clips marked ready, 220 pairs open."""
    project = make_project(name="Synthetic labels", overlap_fraction=0.0, honeypot_rate=0.0)
    trajs = [
        trajectory_rollout(project=project, policy=policy, steps=300, seed=seed)
        for policy in ("random", "gait")
        for seed in range(2)
    ]
    mark_clips_ready(trajs)
    pairs_sample(project=project, n=220, rng=np.random.default_rng(0))
    return project


def _rewards(project) -> dict[int, np.ndarray]:
    segments = Segment.objects.filter(project=project).select_related("trajectory")
    return {k: v.rewards for k, v in segment_arrays(segments=segments).items()}


def _judgements(synthetic):
    return list(Judgement.objects.filter(annotator=synthetic.user).select_related("pair"))


def test_an_oracle_answers_every_pair_like_the_true_returns_in_segment_terms(project):
    synthetic = synthetic_annotator_create(project=project, teacher="oracle")
    assert synthetic.user.groups.filter(name=SYNTHETIC_GROUP).exists()
    assert not synthetic.user.has_usable_password()  # nobody logs in as a script
    assert Membership.objects.get(project=project, user=synthetic.user).qualified_at is not None

    assert synthetic_label(synthetic=synthetic, project=project, n=60) == 60
    synthetic.refresh_from_db()
    assert synthetic.labels_given == 60 and "Gave 60 of 60" in synthetic.note
    judgements = _judgements(synthetic)
    assert len(judgements) == 60
    # Both screen orders were shown, and every stored answer (segment terms) agrees with the true returns.
    assert {j.left_is_a for j in judgements} == {True, False}
    for j in judgements:
        ra, rb = j.pair.segment_a.true_return, j.pair.segment_b.true_return
        assert j.choice == ("a" if ra > rb else "b"), (j.pk, ra, rb, j.left_is_a)
    assert all(a.state == "submitted" for a in Assignment.objects.filter(annotator=synthetic.user))


def test_a_mistake_teacher_flips_about_the_share_it_is_told_to(project):
    synthetic = synthetic_annotator_create(project=project, teacher="mistake", params={"eps": 0.3}, seed=7)
    assert synthetic.params == {"eps": 0.3}
    assert synthetic_label(synthetic=synthetic, project=project, n=220) == 220
    judgements = _judgements(synthetic)
    wrong = sum(
        j.choice != ("a" if j.pair.segment_a.true_return > j.pair.segment_b.true_return else "b") for j in judgements
    )
    # Binomial(220, 0.3): sd 0.031; four sd either side.
    assert 0.3 - 0.125 < wrong / len(judgements) < 0.3 + 0.125, wrong


@pytest.mark.parametrize(
    ("teacher", "params"),
    [
        ("noisy", {"beta": 50.0}),
        ("equal", {"threshold": 3.0}),
        ("skip", {"threshold": 5.0}),
        ("myopic", {"gamma": 0.5}),
    ],
)
def test_each_teacher_answers_as_its_b_pref_model_would(project, teacher, params):
    synthetic = synthetic_annotator_create(project=project, teacher=teacher, params=params)
    assert synthetic_label(synthetic=synthetic, project=project, n=40) == 40
    rewards = _rewards(project)
    expected = getattr(teachers, teacher)(**params)
    judgements = _judgements(synthetic)
    agree = 0
    for j in judgements:
        want = expected.judge(rewards[j.pair.segment_a_id], rewards[j.pair.segment_b_id], np.random.default_rng(0))[0]
        agree += j.choice == want
    if teacher == "noisy":  # Boltzmann with a high beta: nearly always the better segment
        assert agree >= 0.85 * len(judgements)
    else:  # deterministic teachers: exactly their answers, mapped back from the screen
        assert agree == len(judgements)
    choices = {j.choice for j in judgements}
    if teacher == "equal":
        assert "equal" in choices
    if teacher == "skip":
        assert "cant_tell" in choices


def test_refusals_say_what_is_wrong(project):
    with pytest.raises(ClipwiseError, match="teacher must be one of"):
        synthetic_annotator_create(project=project, teacher="genius")
    with pytest.raises(ClipwiseError, match="takes eps, not 'beta'"):
        synthetic_annotator_create(project=project, teacher="mistake", params={"beta": 1})
    with pytest.raises(ClipwiseError, match=re.escape("eps of the mistake teacher must be at least 0 and at most 1")):
        synthetic_annotator_create(project=project, teacher="mistake", params={"eps": 1.5})
    with pytest.raises(ClipwiseError, match="must be a number"):
        synthetic_annotator_create(project=project, teacher="noisy", params={"beta": "hot"})
    assert not SyntheticAnnotator.objects.exists()


def test_no_rewards_means_no_synthetic_labels_and_nothing_leased():
    project = make_project(name="Human uploads")
    arrays = trajectory_arrays(project.environment, 120, seed=1)
    del arrays["rewards"]
    traj = trajectory_create_from_upload(project=project, fileobj=npz_bytes(**arrays))
    other = trajectory_rollout(project=project, policy="random", steps=120, seed=3)
    mark_clips_ready([traj, other])
    pairs_sample(project=project, n=10, rng=np.random.default_rng(0))
    with pytest.raises(ClipwiseError, match="have no true rewards") as refused:
        synthetic_labeling_start(project=project, teacher="oracle", n_labels=10)
    assert refused.value.code == "no_rewards"
    assert not SyntheticAnnotator.objects.exists()
    synthetic = synthetic_annotator_create(project=project, teacher="oracle")
    with pytest.raises(ClipwiseError, match="have no true rewards"):
        synthetic_label(synthetic=synthetic, project=project, n=10)
    assert not Assignment.objects.filter(annotator=synthetic.user).exists()
    synthetic.refresh_from_db()
    assert "no true rewards" in synthetic.note


def test_it_stops_when_nothing_is_left_or_when_it_is_paused(project):
    synthetic = synthetic_annotator_create(project=project, teacher="oracle")
    synthetic_labeling_start(project=project, n_labels=500, synthetic=synthetic)
    synthetic.refresh_from_db()
    assert synthetic.labels_requested == 500 and synthetic.busy
    assert synthetic_label(synthetic=synthetic, project=project, n=500) == 220  # every open pair, once
    synthetic.refresh_from_db()
    assert synthetic.labels_given == 220 and synthetic.labels_requested == 220 and not synthetic.busy
    assert "No pair is waiting" in synthetic.note

    paused = synthetic_annotator_create(project=project, teacher="oracle")
    Membership.objects.filter(user=paused.user).update(status=Membership.Status.PAUSED)
    assert synthetic_label(synthetic=paused, project=project, n=5) == 0
    paused.refresh_from_db()
    assert "paused" in paused.note


def test_the_dashboard_marks_synthetic_annotators(project):
    pm = make_user("pm", role=PROJECT_MANAGER)
    person = make_user("ada")
    make_qualified(person, project)
    synthetic = synthetic_annotator_create(project=project, teacher="mistake", params={"eps": 0.3})
    synthetic_label(synthetic=synthetic, project=project, n=12)
    quality_computed(project)  # the annotator table comes with the quality worker's snapshot
    client = Client()
    client.force_login(pm)
    html = client.get(f"/projects/{project.pk}/dashboard/").content.decode()
    row = re.search(rf'<tr[^>]*data-annotator="{synthetic.user.username}".*?</tr>', html, re.S).group(0)
    assert "data-synthetic" in row and "synthetic · mistake (eps 0.3)" in row
    human = re.search(r'<tr[^>]*data-annotator="ada".*?</tr>', html, re.S).group(0)
    assert "data-synthetic" not in human
    assert f'href="/projects/{project.pk}/runs/"' in html  # the dashboard links to the reward models


@pytest.mark.django_db(transaction=True)
@pytest.mark.worker
@pytest.mark.slow
def test_queued_labeling_runs_in_the_worker(celery_worker):
    project = make_project(name="Synthetic in the worker", overlap_fraction=0.0, honeypot_rate=0.0)
    with transaction.atomic():  # ready before the worker hears of the clips: it renders nothing
        trajs = [trajectory_rollout(project=project, policy=p, steps=150, seed=1) for p in ("random", "gait")]
        mark_clips_ready(trajs)
    pairs_sample(project=project, n=20, rng=np.random.default_rng(1))
    made = synthetic_labeling_start(project=project, teacher="oracle", n_labels=15, count=2, seed=3)
    assert len(made) == 2 and all(s.labels_requested == 15 for s in made)

    def done():
        return all(s.labels_given == 15 for s in SyntheticAnnotator.objects.all())

    wait_until(done, timeout=120, what="two synthetic annotators to give 15 labels each")
    assert Judgement.objects.filter(annotator__synthetic__in=made).count() == 30
    assert not any(s.busy for s in SyntheticAnnotator.objects.all())


def test_a_run_can_train_on_peoples_labels_or_on_the_synthetic_ones_only(project):
    """Three oracles label 20 pairs; three people (through the same leasing) label 15 others."""
    for _ in range(3):
        assert (
            synthetic_label(
                synthetic=synthetic_annotator_create(project=project, teacher="oracle"), project=project, n=20
            )
            == 20
        )
    people = [make_user(f"person{i}") for i in range(3)]
    for person in people:
        make_qualified(person, project)
        for _ in range(15):
            lease = pair_next_for(annotator=person, project=project)
            judgement_submit(
                annotator=person, assignment_token=lease.token, choice="left", client_id=uuid.uuid4(), decision_ms=700
            )
    synthetic_pairs = set(
        Judgement.objects.filter(annotator__synthetic__isnull=False).values_list("pair_id", flat=True)
    )
    people_pairs = set(Judgement.objects.filter(annotator__in=people).values_list("pair_id", flat=True))
    assert len(synthetic_pairs) == 20 and len(people_pairs) == 15 and not synthetic_pairs & people_pairs
    assert Preference.objects.filter(pair__project=project).count() == 35

    def segment_pairs(ids):
        return {(a, b) for a, b, _ in training_preferences(project=project, voters=ids)}

    by_pk = {p.pk: (p.segment_a_id, p.segment_b_id) for p in Pair.objects.filter(project=project)}
    assert segment_pairs("human") == {by_pk[pk] for pk in people_pairs}
    assert segment_pairs("synthetic") == {by_pk[pk] for pk in synthetic_pairs}
    assert len(segment_pairs("all")) == 35
    assert usable_preference_count(project=project, voters="human") == 15
    run = run_start(project=project, voters="human")
    assert run.voters == "human" and run.n_preferences == 15
    run.delete()
    with pytest.raises(ClipwiseError, match="voters must be one of all, human, synthetic"):
        run_start(project=project, voters="robots")
