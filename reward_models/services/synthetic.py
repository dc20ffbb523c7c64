"""Synthetic annotators: B-Pref scripted teachers with accounts, labeling through the judgement service.

They are ordinary users in the "synthetic annotator" group, admitted to the project as
qualified (the qualification test checks human attention, not a script), and they answer
leased pairs with judgement_submit exactly as a person's page does: the teacher sees the
pair in screen order and its answer is mapped back to segment terms by the service.
"""

import secrets
import uuid

import numpy as np
from django.contrib.auth import get_user_model
from django.contrib.auth.models import Group
from django.db import transaction
from django.db.models import F
from django.utils import timezone

from annotation.errors import ClipwiseError
from annotation.models import Membership, Pair, Project, Segment
from annotation.services.assignment import judgement_submit, pair_next_for
from reward_models.models import SyntheticAnnotator
from reward_models.selectors import segment_arrays

SYNTHETIC_GROUP = "synthetic annotator"

#: Teacher -> (factory in reward_models.ml.teachers, its parameter names with defaults).
TEACHER_PARAMS = {
    "oracle": {},
    "mistake": {"eps": 0.1},
    "noisy": {"beta": 1.0},
    "equal": {"threshold": 1.0},
    "skip": {"threshold": 0.0},
    "myopic": {"gamma": 0.9},
}


def synthetic_annotator_create(*, project: Project, teacher: str, params: dict | None = None, seed: int = 0) -> SyntheticAnnotator:
    """Create a synthetic annotator account for a teacher and admit it to the project, qualified."""
    if teacher not in TEACHER_PARAMS:
        raise ClipwiseError(f"teacher must be one of {', '.join(TEACHER_PARAMS)}.", field="teacher")
    values = dict(TEACHER_PARAMS[teacher])
    for key, value in (params or {}).items():
        if key not in values:
            raise ClipwiseError(f"the {teacher} teacher takes {', '.join(values) or 'no parameters'}, not {key!r}.", field="params")
        values[key] = float(value)
    User = get_user_model()
    with transaction.atomic():
        user = User.objects.create_user(username=f"synthetic-{teacher}-{secrets.token_hex(3)}", password=None)
        user.groups.add(Group.objects.get_or_create(name=SYNTHETIC_GROUP)[0])
        Membership.objects.create(project=project, user=user, qualified_at=timezone.now())
        return SyntheticAnnotator.objects.create(user=user, teacher=teacher, params=values, seed=seed)


def _teacher(synthetic: SyntheticAnnotator):
    from reward_models.ml import teachers

    return getattr(teachers, synthetic.teacher)(**synthetic.params)


def synthetic_label(*, synthetic: SyntheticAnnotator, project: Project, n: int) -> int:
    """Let a synthetic annotator answer up to n pairs; returns how many it answered.

    Needs true per-step rewards in the trajectories (rollouts and uploads with rewards).
    """
    teacher = _teacher(synthetic)
    rng = np.random.default_rng([synthetic.seed, synthetic.labels_given])
    cache: dict[int, np.ndarray] = {}
    answered = 0
    for _ in range(n):
        lease = pair_next_for(annotator=synthetic.user, project=project)
        if lease is None:
            break
        pair = Pair.objects.only("segment_a_id", "segment_b_id").get(pk=lease.pair_id)
        left, right = (pair.segment_a_id, pair.segment_b_id) if lease.left_is_a else (pair.segment_b_id, pair.segment_a_id)
        missing = [s for s in (left, right) if s not in cache]
        if missing:
            for seg_id, arrays in segment_arrays(segments=Segment.objects.select_related("trajectory").filter(pk__in=missing)).items():
                if arrays.rewards is None:
                    raise ClipwiseError(
                        f"Segment {seg_id} has no true rewards; synthetic annotators need trajectories with rewards.",
                        code="no_rewards",
                    )
                cache[seg_id] = arrays.rewards
        choice = teacher.judge(cache[left], cache[right], rng)[0]  # in screen terms: a = left
        screen = {"a": "left", "b": "right"}.get(choice, choice)
        judgement_submit(
            annotator=synthetic.user, assignment_token=lease.token, choice=screen, client_id=uuid.uuid4(), decision_ms=None
        )
        answered += 1
    SyntheticAnnotator.objects.filter(pk=synthetic.pk).update(labels_given=F("labels_given") + answered)
    return answered
