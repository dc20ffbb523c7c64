"""Judgements are append-only (ORM, SQL triggers, admin), and a void takes a vote out without rewriting it.

Regression tests for issue 16, "History can be rewritten": a judgement deleted in the admin left a
pair counting 5 votes with 4 judgements; now nothing deletes or edits one, and a PM's void keeps the
pair's count equal to the judgements that count.
"""

import threading
import uuid

import pytest
from django.db import DatabaseError, IntegrityError, close_old_connections, connection, transaction
from django.db.models import ProtectedError

from annotation.access.roles import ANNOTATOR, PROJECT_MANAGER
from annotation.core.errors import ClipwiseError, Conflict
from annotation.datasets.filters import DatasetFilters
from annotation.datasets.selectors import preference_rows, preference_values, preferences_filtered
from annotation.labeling.judging import judgement_submit, pair_vote_follow_up
from annotation.labeling.leasing import pair_next_for
from annotation.labeling.pairs import pair_create
from annotation.labeling.selectors import crowd_judgements
from annotation.labeling.voiding import judgement_void
from annotation.models import AppendOnlyError, Judgement, JudgementVoid, Pair, Preference, Slot
from annotation.quality.answers import work_answers
from annotation.quality.figures import annotator_activity, project_judgement_count

from factories import make_judged_pairs, make_project, make_qualified, make_ready_segments, make_user


def _vote(project, pair, choices: list[str]) -> list[Judgement]:
    """New annotators answer the pair through the real lease and submit path (segment terms a/b/equal)."""
    made = []
    for choice in choices:
        user = make_user(f"u{uuid.uuid4().hex[:8]}", role=ANNOTATOR)
        make_qualified(user, project)
        lease = pair_next_for(annotator=user, project=project)
        assert lease.pair_id == pair.pk
        screen = {"a": "left" if lease.left_is_a else "right", "b": "right" if lease.left_is_a else "left"}
        result = judgement_submit(
            annotator=user, assignment_token=lease.token, choice=screen.get(choice, choice),
            client_id=uuid.uuid4(), decision_ms=1000,
        )  # fmt: skip
        made.append(result.judgement)
    return made


def _consistent(pair: Pair) -> None:
    """The pair's counter equals the judgements that count; slots are filled by every judgement, voided or not."""
    pair.refresh_from_db()
    counted = Judgement.objects.filter(pair=pair).count()
    assert pair.votes == counted
    assert Slot.objects.filter(pair=pair, filled=True).count() == Judgement.with_voided.filter(pair=pair).count()
    preference = Preference.objects.filter(pair=pair).first()
    if preference is not None:
        assert preference.n_votes == counted


@pytest.fixture
def voted(db):
    project = make_project(votes_per_pair=3, max_votes_per_pair=5)
    segs = make_ready_segments(project, 2)
    pair = pair_create(project=project, segment_a=segs[0], segment_b=segs[1])
    judgements = _vote(project, pair, ["a", "a", "b"])
    pm = make_user(f"pm{uuid.uuid4().hex[:6]}", role=PROJECT_MANAGER)
    return project, pair, judgements, pm


# --- append-only ------------------------------------------------------------------------------


def test_orm_refuses_to_change_or_delete_a_judgement(voted):
    _, pair, (j, *_), _ = voted
    j.choice = "b"
    with pytest.raises(AppendOnlyError):
        j.save()
    with pytest.raises(AppendOnlyError):
        j.save(update_fields=["choice", "flagged"])
    with pytest.raises(AppendOnlyError):
        Judgement.objects.filter(pk=j.pk).update(choice="b")
    with pytest.raises(AppendOnlyError):
        Judgement.with_voided.filter(pk=j.pk).delete()
    with pytest.raises(AppendOnlyError):
        j.delete()
    # The review flag is the one thing that changes (quality checks set it, a PM clears it).
    assert Judgement.objects.filter(pk=j.pk).update(flagged=True) == 1
    j.refresh_from_db()
    assert (j.choice, j.flagged) == ("a", True)


def test_database_refuses_raw_sql_and_cascades(voted):
    _, pair, (j, *_), _ = voted
    for sql in (
        "UPDATE annotation_judgement SET choice = 'b' WHERE id = %s",
        "UPDATE annotation_judgement SET decision_ms = decision_ms + 1, flagged = true WHERE id = %s",
        "DELETE FROM annotation_judgement WHERE id = %s",
    ):
        refused = pytest.raises((IntegrityError, DatabaseError), match="append-only")
        with refused, transaction.atomic(), connection.cursor() as cur:
            cur.execute(sql, [j.pk])
    with transaction.atomic(), connection.cursor() as cur:
        cur.execute("UPDATE annotation_judgement SET flagged = true WHERE id = %s", [j.pk])
    j.refresh_from_db()
    assert j.choice == "a" and j.flagged
    # Deleting the pair or the annotator would cascade into the judgements: refused before SQL.
    with pytest.raises(ProtectedError):
        Pair.objects.filter(pk=pair.pk).delete()
    with pytest.raises(ProtectedError):
        j.annotator.delete()
    assert Judgement.objects.filter(pair=pair).count() == 3


def test_a_void_is_permanent(voted):
    _, _, (j, *_), pm = voted
    void = judgement_void(judgement_id=j.pk, author=pm, reason="Answered without watching.")
    with pytest.raises(AppendOnlyError):
        void.save()
    with pytest.raises(AppendOnlyError):
        void.delete()
    refused = pytest.raises((IntegrityError, DatabaseError), match="permanent")
    with refused, transaction.atomic(), connection.cursor() as cur:
        cur.execute("DELETE FROM annotation_judgementvoid WHERE id = %s", [void.pk])
    assert JudgementVoid.objects.filter(pk=void.pk).exists()


# --- voiding ----------------------------------------------------------------------------------


def test_void_reopens_the_pair_and_the_replacement_is_aggregated_without_it(voted):
    project, pair, (a1, a2, b1), pm = voted
    pair.refresh_from_db()
    assert (pair.state, pair.preference.outcome) == (Pair.State.COMPLETE, "a")

    judgement_void(judgement_id=a1.pk, author=pm, reason="Spam account: answered 'left' to everything.")

    pair.refresh_from_db()
    assert pair.state == Pair.State.OPEN and pair.votes == 2 and pair.completed_at is None
    assert not Preference.objects.filter(pair=pair).exists()  # no outcome until a vote replaces the voided one
    _consistent(pair)
    assert Judgement.with_voided.filter(pair=pair).count() == 3  # the voided judgement is still there, marked
    assert a1.voided and not a2.voided
    assert project_judgement_count(project=project) == 2

    # The replacement goes through the hot path (one SQL statement) and is aggregated on a2, b1 and itself.
    _vote(project, pair, ["b"])
    pair.refresh_from_db()
    assert pair.state == Pair.State.COMPLETE and pair.votes == 3
    pref = Preference.objects.get(pair=pair)
    assert (pref.outcome, pref.votes_a, pref.votes_b) == ("b", 1, 2)
    _consistent(pair)


def test_exports_and_training_inputs_leave_voided_votes_out(db):
    project = make_project()
    segs = make_ready_segments(project, 3)
    people = [make_user(f"v{i}{uuid.uuid4().hex[:6]}", role=ANNOTATOR) for i in range(3)]
    (pair,) = make_judged_pairs(project, segs, [[(people[0], "a"), (people[1], "a"), (people[2], "b")]])
    pm = make_user(f"pm{uuid.uuid4().hex[:6]}", role=PROJECT_MANAGER)
    voided = Judgement.objects.get(pair=pair, annotator=people[2])
    judgement_void(judgement_id=voided.pk, author=pm, reason="Duplicate account of v0.")

    # The pair waits for a replacement: no preference to export or train on meanwhile.
    assert not preferences_filtered(project=project, filters=DatasetFilters()).exists()
    # Once it is complete again, its voters are the judgements that count.
    Preference.objects.create(pair=pair, outcome="a", mu_a=1.0, votes_a=2, agreement=1.0)
    chosen = preference_values(preferences_filtered(project=project, filters=DatasetFilters()))
    rows = list(preference_rows(preferences=chosen, project_id=project.pk))
    assert len(rows) == 1 and len(rows[0]["annotators"]) == 2


def test_void_needs_a_reason_and_refuses_honeypots_and_twice(voted):
    project, pair, (a1, *_), pm = voted
    with pytest.raises(ClipwiseError) as exc:
        judgement_void(judgement_id=a1.pk, author=pm, reason="   ")
    assert exc.value.field == "reason"
    assert not JudgementVoid.objects.exists()
    judgement_void(judgement_id=a1.pk, author=pm, reason="Wrong project instructions shown.")
    with pytest.raises(Conflict) as exc:
        judgement_void(judgement_id=a1.pk, author=pm, reason="again")
    assert exc.value.code == "already_voided"
    pair.refresh_from_db()
    assert pair.votes == 2  # the refused second void changed nothing

    segs = make_ready_segments(project, 2, seed=3)
    (honeypot,) = make_judged_pairs(project, segs, [[(pm, "a")]], kind=Pair.Kind.HONEYPOT)
    with pytest.raises(ClipwiseError, match="honeypot"):
        judgement_void(judgement_id=Judgement.objects.get(pair=honeypot).pk, author=pm, reason="Not a vote.")


def test_a_split_pair_after_a_void_gets_its_extra_slot(voted):
    """The split rule adds slot number max + 1: after a void the slots are no longer 0..required-1."""
    project, pair, (a1, a2, b1), pm = voted
    judgement_void(judgement_id=a2.pk, author=pm, reason="Answered in 0.2 s.")
    _vote(project, pair, ["equal"])  # a, b, equal: a 1-1-1 split asks for a fourth vote
    pair.refresh_from_db()
    assert pair.state == Pair.State.OPEN and pair.required_votes == 4
    assert sorted(Slot.objects.filter(pair=pair).values_list("number", flat=True)) == [0, 1, 2, 3, 4]
    _vote(project, pair, ["b"])
    pair.refresh_from_db()
    assert pair.state == Pair.State.COMPLETE and pair.preference.outcome == "b"
    _consistent(pair)


@pytest.mark.django_db(transaction=True)
def test_two_pms_voiding_one_judgement_at_once_make_one_void():
    project = make_project(votes_per_pair=3)
    segs = make_ready_segments(project, 2)
    pair = pair_create(project=project, segment_a=segs[0], segment_b=segs[1])
    target, *_ = _vote(project, pair, ["a", "a", "b"])
    pms = [make_user(f"pm{i}{uuid.uuid4().hex[:6]}", role=PROJECT_MANAGER) for i in range(2)]
    barrier = threading.Barrier(2)
    results: list[object] = []

    def void_as(pm):
        try:
            barrier.wait(timeout=10)
            results.append(judgement_void(judgement_id=target.pk, author=pm, reason=f"{pm.username}: spam"))
        except Exception as exc:  # noqa: BLE001 - the refusal is what we count
            results.append(exc)
        finally:
            close_old_connections()
            connection.close()

    threads = [threading.Thread(target=void_as, args=(pm,)) for pm in pms]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=30)
    voids = [r for r in results if isinstance(r, JudgementVoid)]
    refusals = [r for r in results if isinstance(r, Conflict)]
    assert len(voids) == 1 and len(refusals) == 1, results
    assert refusals[0].code == "already_voided"
    assert JudgementVoid.objects.filter(judgement_id=target.pk).count() == 1
    pair.refresh_from_db()
    assert pair.votes == 2 and Slot.objects.filter(pair=pair).count() == 4
    _consistent(pair)


def test_quality_figures_leave_voided_votes_out(voted):
    """The SQL reads (annotator activity, the crowd model's answers) skip voided votes like the ORM ones."""
    project, pair, (a1, a2, b1), pm = voted
    before_activity = annotator_activity(work_answers(project=project))
    assert str(a1.annotator_id) in before_activity
    pair_ids, annotator_ids, *_ = crowd_judgements(project=project)
    assert a1.annotator_id in annotator_ids

    judgement_void(judgement_id=a1.pk, author=pm, reason="Bot.")
    _vote(project, pair, ["a"])  # the replacement completes the pair again
    after_activity = annotator_activity(work_answers(project=project))
    assert str(a1.annotator_id) not in after_activity
    assert sum(f["judgements"] for f in after_activity.values()) == 3 == project_judgement_count(project=project)
    pair_ids, annotator_ids, *_ = crowd_judgements(project=project)
    assert a1.annotator_id not in annotator_ids and len(annotator_ids) == 3


def _race_void_and_last_vote() -> Pair:
    """A pair with votes a, b; at once a PM voids the a while a third annotator's answer (a) comes in."""
    project = make_project(votes_per_pair=3)
    segs = make_ready_segments(project, 2)
    pair = pair_create(project=project, segment_a=segs[0], segment_b=segs[1])
    first, _ = _vote(project, pair, ["a", "b"])
    last = make_user(f"u{uuid.uuid4().hex[:8]}", role=ANNOTATOR)
    make_qualified(last, project)
    lease = pair_next_for(annotator=last, project=project)
    pm = make_user(f"pm{uuid.uuid4().hex[:6]}", role=PROJECT_MANAGER)
    barrier = threading.Barrier(2)
    errors: list[BaseException] = []

    def run(job):
        try:
            barrier.wait(timeout=10)
            job()
        except BaseException as exc:  # noqa: BLE001 - reported below
            errors.append(exc)
        finally:
            connection.close()

    jobs = [
        lambda: judgement_void(judgement_id=first.pk, author=pm, reason="Race."),
        lambda: judgement_submit(
            annotator=last,
            assignment_token=lease.token,
            choice="left" if lease.left_is_a else "right",
            client_id=uuid.uuid4(),
            decision_ms=1000,
        ),  # fmt: skip
    ]
    threads = [threading.Thread(target=run, args=(job,)) for job in jobs]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=30)
    assert not errors, errors
    pair_vote_follow_up(pair_id=pair.pk)  # what the beat sweep does for a vote whose follow-up was cut short
    return pair


@pytest.mark.django_db(transaction=True)
def test_a_void_racing_the_last_vote_keeps_the_count_and_the_preference_true():
    """Whichever lands first, the pair ends with the two votes that count, open for one more, and no preference."""
    for _ in range(3):
        pair = _race_void_and_last_vote()
        pair.refresh_from_db()
        assert pair.votes == 2 and pair.state == Pair.State.OPEN
        _consistent(pair)
        assert not Preference.objects.filter(pair=pair).exists()
