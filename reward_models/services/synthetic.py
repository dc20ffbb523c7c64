"""Synthetic annotators: B-Pref scripted teachers with accounts, labeling through the judgement service.

They are ordinary users in the "synthetic annotator" group, admitted to the project as
qualified (the qualification test checks human attention, not a script), and they answer
leased pairs with judgement_submit exactly as a person's page does: the teacher sees the
pair in screen order and its answer is mapped back to segment terms by the service. Their
answers count like anyone's (majority vote, honeypots, agreement); the PM dashboard marks
them as synthetic.
"""

import logging
import math
import re
import secrets
import uuid

import numpy as np
from django.contrib.auth import get_user_model
from django.contrib.auth.models import Group
from django.db import transaction
from django.db.models import F
from django.db.models.functions import Greatest
from django.utils import timezone

from annotation.access.roles import SYNTHETIC_ANNOTATOR
from annotation.core.errors import ClipwiseError, Conflict, NotAllowed
from annotation.core.jobs import publish
from annotation.labeling.judging import judgement_submit
from annotation.labeling.leasing import pair_next_for
from annotation.models import Clip, Membership, Pair, Project, Segment, Trajectory
from config.celery import TASK_SYNTHETIC_LABEL
from reward_models.ml.teachers import TEACHERS, ScriptedTeacher
from reward_models.models import SyntheticAnnotator
from reward_models.selectors import segment_arrays

logger = logging.getLogger(__name__)

SYNTHETIC_GROUP = SYNTHETIC_ANNOTATOR

#: Teacher -> its parameters (name -> (default, lowest, highest, whether the lowest is allowed)):
#: a view of reward_models.ml.teachers.TEACHERS, which holds them beside the factories.
TEACHER_PARAMS: dict[str, dict[str, tuple[float, float, float, bool]]] = {
    name: params for name, (_factory, params) in TEACHERS.items()
}
#: Most labels one request may ask a synthetic annotator for.
MAX_LABELS = 100_000


def teacher_params_validate(*, teacher: str, params: dict | None) -> dict[str, float]:
    """The teacher's parameters with defaults filled in, or a ClipwiseError saying which one is wrong."""
    if teacher not in TEACHER_PARAMS:
        raise ClipwiseError(f"teacher must be one of {', '.join(TEACHER_PARAMS)}.", field="teacher")
    spec = TEACHER_PARAMS[teacher]
    values = {name: default for name, (default, *_rest) in spec.items()}
    for key, value in (params or {}).items():
        if key not in spec:
            takes = ", ".join(spec) or "no parameters"
            raise ClipwiseError(f"The {teacher} teacher takes {takes}, not {key!r}.", field="params")
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise ClipwiseError(f"{key} must be a number, not {value!r}.", field="params") from None
        _default, low, high, low_ok = spec[key]
        if not math.isfinite(number) or number > high or number < low or (number == low and not low_ok):
            bound = f"{'at least' if low_ok else 'above'} {low:g}" + (
                "" if math.isinf(high) else f" and at most {high:g}"
            )
            raise ClipwiseError(f"{key} of the {teacher} teacher must be {bound}, not {value!r}.", field="params")
        values[key] = number
    return values


def synthetic_annotator_create(
    *, project: Project, teacher: str, params: dict | None = None, seed: int = 0
) -> SyntheticAnnotator:
    """Create a synthetic annotator account for a teacher and admit it to the project, qualified."""
    values = teacher_params_validate(teacher=teacher, params=params)
    User = get_user_model()
    with transaction.atomic():
        user = User.objects.create_user(username=f"synthetic-{teacher}-{secrets.token_hex(3)}", password=None)
        user.groups.add(Group.objects.get_or_create(name=SYNTHETIC_GROUP)[0])
        Membership.objects.create(project=project, user=user, qualified_at=timezone.now())
        return SyntheticAnnotator.objects.create(user=user, teacher=teacher, params=values, seed=seed)


def synthetic_labeling_start(
    *,
    project: Project,
    n_labels: int,
    teacher: str = "",
    params: dict | None = None,
    count: int = 1,
    seed: int = 0,
    synthetic: SyntheticAnnotator | None = None,
) -> list[SyntheticAnnotator]:
    """Queue synthetic labeling: create `count` new annotators of a teacher (or reuse one) and enqueue their work.

    Each annotator answers up to n_labels pairs in a default-queue worker
    (reward_models.tasks.synthetic_label), enqueued when the transaction commits.
    """
    if not 1 <= int(n_labels) <= MAX_LABELS:
        raise ClipwiseError(f"Ask for between 1 and {MAX_LABELS:,} labels.", field="n_labels")
    if not 1 <= int(count) <= 10:
        raise ClipwiseError("Start between 1 and 10 synthetic annotators at a time.", field="count")
    project_rewards_check(project=project)
    with transaction.atomic():
        if synthetic is not None:
            if not Membership.objects.filter(project=project, user_id=synthetic.user_id).exists():
                raise ClipwiseError(
                    f"{synthetic.user.username} is not admitted to {project.name!r}.", field="synthetic"
                )
            made = [synthetic]
        else:
            made = [
                synthetic_annotator_create(project=project, teacher=teacher, params=params, seed=int(seed) + i)
                for i in range(int(count))
            ]
        ids = [s.pk for s in made]
        SyntheticAnnotator.objects.filter(pk__in=ids).update(
            labels_requested=F("labels_requested") + int(n_labels), note=""
        )
        transaction.on_commit(lambda: _enqueue(ids, project.pk, int(n_labels)))
    for s in made:
        s.refresh_from_db()
    return made


#: The note of a labeling request the broker did not take (no sweep sends it later: the PM asks again).
NOT_QUEUED = "The task queue could not be reached, so nothing was started; ask again once it is back."


def _enqueue(ids: list[int], project_id: int, n: int) -> None:
    """Publish each annotator's labeling task; a request the broker does not take is taken back, with a note.

    Runs after the commit: raising here would answer 500 after the write, and leave the labels
    counted as requested with no task to give them.
    """
    for synthetic_id in ids:
        if not publish(TASK_SYNTHETIC_LABEL, synthetic_id, project_id, n):
            _finish(SyntheticAnnotator(pk=synthetic_id), answered=0, n=n, note=NOT_QUEUED)


def project_rewards_check(*, project: Project) -> None:
    """Refuse (ClipwiseError) when some of the project's servable trajectories carry no true rewards."""
    without = (
        Trajectory.objects.filter(project=project, has_rewards=False, segments__clip__status=Clip.Status.READY)
        .distinct()
        .count()
    )
    if without:
        raise ClipwiseError(
            f"{without} of {project.name!r}'s trajectories have no true rewards; synthetic annotators answer from "
            "true rewards, so they can only label projects whose trajectories all have them (rollouts, or uploads "
            "with a `rewards` array).",
            code="no_rewards",
        )


def synthetic_project_for(synthetic: SyntheticAnnotator) -> Project | None:
    """The project a synthetic annotator was admitted to."""
    membership = Membership.objects.filter(user_id=synthetic.user_id).select_related("project").first()
    return membership.project if membership else None


def _teacher(synthetic: SyntheticAnnotator) -> ScriptedTeacher:
    factory, _params = TEACHERS[synthetic.teacher]
    return factory(**synthetic.params)


def synthetic_label(*, synthetic: SyntheticAnnotator, project: Project, n: int) -> int:
    """Let a synthetic annotator answer up to n pairs; returns how many it answered.

    Stops early when nothing is waiting for it, or when its membership stops allowing work
    (a PM paused it, or its honeypot accuracy did). Needs true per-step rewards in the
    trajectories (rollouts and uploads with rewards); refuses before leasing anything if
    some have none. ``labels_given`` grows as it goes (every PROGRESS_EVERY answers), and
    ``note`` says how the task ended.
    """
    try:
        project_rewards_check(project=project)
    except ClipwiseError as exc:
        _finish(synthetic, answered=0, n=n, note=exc.message)
        raise
    teacher = _teacher(synthetic)
    rng = np.random.default_rng([synthetic.seed, synthetic.labels_given])
    cache: dict[int, np.ndarray] = {}
    answered = reported = 0
    note = ""
    try:
        for _ in range(n):
            try:
                lease = pair_next_for(annotator=synthetic.user, project=project)
            except NotAllowed as exc:
                note = exc.message
                break
            if lease is None:
                note = "No pair is waiting for it; sample more pairs, then ask again."
                break
            pair = Pair.objects.only("segment_a_id", "segment_b_id").get(pk=lease.pair_id)
            a, b = pair.segment_a_id, pair.segment_b_id
            left, right = (a, b) if lease.left_is_a else (b, a)
            missing = [s for s in (left, right) if s not in cache]
            if missing:
                segments = Segment.objects.select_related("trajectory").filter(pk__in=missing)
                for seg_id, arrays in segment_arrays(segments=segments).items():
                    if arrays.rewards is None:  # a trajectory without rewards arrived since the check
                        raise ClipwiseError(
                            f"Segment {seg_id} has no true rewards; synthetic annotators need trajectories with rewards.",
                            code="no_rewards",
                        )
                    cache[seg_id] = arrays.rewards
            choice = teacher.judge(cache[left], cache[right], rng)[0]  # in screen terms: "a" is the left clip
            screen = {"a": "left", "b": "right"}.get(choice, choice)
            try:
                judgement_submit(
                    annotator=synthetic.user, assignment_token=lease.token, choice=screen, client_id=uuid.uuid4(),
                    decision_ms=None,
                )  # fmt: skip
            except NotAllowed as exc:
                note = exc.message
                break
            except Conflict as exc:  # the lease ran out and the pair filled meanwhile: on to the next
                logger.info("synthetic annotator %s: %s", synthetic.user.username, exc.message)
                continue
            answered += 1
            if answered - reported >= PROGRESS_EVERY:
                SyntheticAnnotator.objects.filter(pk=synthetic.pk).update(
                    labels_given=F("labels_given") + answered - reported
                )
                reported = answered
    except ClipwiseError as exc:
        note = exc.message
        raise
    except Exception as exc:  # a crash: record it where the PM looks, then let Celery log it
        note = f"{CRASHED} {type(exc).__name__}: {exc}"[:240]
        raise
    finally:
        SyntheticAnnotator.objects.filter(pk=synthetic.pk).update(labels_given=F("labels_given") + answered - reported)
        _finish(synthetic, answered=answered, n=n, note=note)
    if note:
        logger.info("synthetic annotator %s stopped after %s of %s: %s", synthetic.user.username, answered, n, note)
    return answered


#: How often (in answers) a labeling task records its progress.
PROGRESS_EVERY = 10


#: The start of a note about a labeling task that crashed.
CRASHED = "The labeling task crashed:"

_NOTE = re.compile(r"^Gave (\d+) of (\d+) labels\.\s*(.*)$", re.S)


def synthetic_last_task(synthetic: SyntheticAnnotator) -> tuple[int, int, str] | None:
    """How its last labeling task ended, read back from ``note``: (answered, asked, why it stopped; "" if it did not)."""
    m = _NOTE.match(synthetic.note or "")
    return (int(m[1]), int(m[2]), m[3].strip()) if m else None


def _finish(synthetic: SyntheticAnnotator, *, answered: int, n: int, note: str) -> None:
    """Record how a labeling task ended; labels it could not give no longer count as requested."""
    text = f"Gave {answered} of {n} labels. {note}".strip() if note else f"Gave {answered} of {n} labels."
    SyntheticAnnotator.objects.filter(pk=synthetic.pk).update(
        labels_requested=Greatest(F("labels_requested") - (n - answered), F("labels_given")), note=text[:300]
    )
