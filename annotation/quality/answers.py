"""A project's work answers as numpy arrays, read in one pass: what every quality figure is computed from.

The quality refresh used to run six reads of the judgements (the overlap rows, the crowd
model's answers, the preferences, and three SQL aggregates), each joining every judgement to
its pair; at 2 million judgements they took 16 s of the refresh's 26. Now one query per table
fetches what all figures need, and the figures are numpy over these arrays
(annotation.quality.figures). On PostgreSQL each column comes back as one buffer of binary
values read straight into numpy (annotation.core.columns: 2 million judgements in about 2 s);
other databases (the SQLite demo) go through the ORM, into the same arrays. Voided judgements are
left out here, so no figure has to.
"""

from dataclasses import dataclass, replace
from datetime import UTC, datetime

import numpy as np
from django.db import connection
from django.utils import timezone

from annotation.core.columns import PG_EPOCH_US, aggregated_columns
from annotation.models import Choice, Judgement, JudgementVoid, Pair, Preference, Project

#: Pair kinds whose judgements are the annotators' work (gold pairs are qualification only).
WORK_KINDS = (Pair.Kind.PRODUCTION, Pair.Kind.OVERLAP, Pair.Kind.HONEYPOT)
#: Codes of the arrays: kinds in WORK_KINDS order, choices, preference outcomes (-1: none).
KIND_CODE = {kind.value: i for i, kind in enumerate(WORK_KINDS)}
CHOICE_CODE = {
    choice: i for i, choice in enumerate((Choice.A.value, Choice.B.value, Choice.EQUAL.value, Choice.CANT_TELL.value))
}
OUTCOME_CODE = {outcome: i for i, outcome in enumerate(Preference.Outcome.values)}
US = 1_000_000


@dataclass(frozen=True)
class WorkAnswers:
    """The counted answers on a project's work pairs; per-pair arrays by pair id, per-answer arrays by time."""

    #: (n_pairs,) pair ids, ascending, and per pair: kind code, complete, preference outcome code, clip A's ms.
    pair_ids: np.ndarray
    pair_kind: np.ndarray
    pair_complete: np.ndarray
    pair_outcome: np.ndarray
    pair_duration_ms: np.ndarray
    #: (n_answers,) in (created_at, id) order: judgement id, index into the pair arrays, annotator id,
    #: choice code, shown with A on the left, decision ms (NaN: not timed), created_at in epoch microseconds.
    ids: np.ndarray
    pair: np.ndarray
    annotator_ids: np.ndarray
    choice: np.ndarray
    left_is_a: np.ndarray
    decision_ms: np.ndarray
    created_us: np.ndarray

    def __len__(self) -> int:
        return len(self.ids)

    def kind(self) -> np.ndarray:
        """The kind code of each answer's pair."""
        return self.pair_kind[self.pair]


def work_answers(*, project: Project) -> WorkAnswers:
    """Every counted answer on the project's work pairs, and those pairs, as arrays (module docstring)."""
    if connection.vendor == "postgresql":
        pairs, answers = _read_aggregated(project_id=int(project.pk))
    else:
        pairs, answers = _read_orm(project=project)
    pair_ids, pair_kind, pair_complete, pair_outcome, pair_duration_ms = pairs
    ids, pair_id, annotator_ids, choice, left_is_a, decision_ms, created_us = answers
    pair_order = np.argsort(pair_ids, kind="stable")
    pair_ids = pair_ids[pair_order]
    voided = _voided_ids(project=project)
    keep = ~np.isin(ids, voided) if len(voided) else np.ones(len(ids), dtype=bool)
    # The pairs are read a moment before the answers: an answer on a pair created in between (a
    # sample, active selection) has no row here and waits for the next refresh.
    keep &= np.isin(pair_id, pair_ids)
    order = np.lexsort((ids[keep], created_us[keep]))
    pick = np.flatnonzero(keep)[order]
    return WorkAnswers(
        pair_ids=pair_ids,
        pair_kind=pair_kind[pair_order],
        pair_complete=pair_complete[pair_order],
        pair_outcome=pair_outcome[pair_order],
        pair_duration_ms=pair_duration_ms[pair_order],
        ids=ids[pick],
        pair=np.searchsorted(pair_ids, pair_id[pick]).astype(np.int64),
        annotator_ids=annotator_ids[pick],
        choice=choice[pick],
        left_is_a=left_is_a[pick],
        decision_ms=decision_ms[pick],
        created_us=created_us[pick],
    )


def with_outcomes(answers: WorkAnswers, *, pairs: np.ndarray, labels: np.ndarray) -> WorkAnswers:
    """The answers with the outcomes a Dawid-Skene fit stored (labeling.aggregation.preferences_store_dawid_skene).

    ``pairs`` index the pair arrays, ``labels`` are the fit's value codes (-1: none). As the store
    does: a pair with a preference takes the fit's label, except an incomparable one (a can't-tell
    majority), which stays; pairs without a preference or a label keep theirs. Computed, not read
    back: the read of 600,000 pairs would cost the refresh a second.
    """
    outcome = answers.pair_outcome.copy()
    incomparable = OUTCOME_CODE[Preference.Outcome.INCOMPARABLE]
    current = outcome[pairs]
    take = (current >= 0) & (current != incomparable) & (labels >= 0)
    fitted = np.array([OUTCOME_CODE[value] for value in (Choice.A, Choice.B, Choice.EQUAL)], dtype=outcome.dtype)
    outcome[pairs[take]] = fitted[labels[take]]
    return replace(answers, pair_outcome=outcome)


def _voided_ids(*, project: Project) -> np.ndarray:
    """Ids of the project's voided judgements (few: a PM's corrections)."""
    return np.fromiter(
        JudgementVoid.objects.filter(judgement__pair__project=project).values_list("judgement_id", flat=True),
        dtype=np.int64,
    )


def _kind_case(column: str) -> str:
    return "CASE " + column + " " + " ".join(f"WHEN '{k}' THEN {c}" for k, c in KIND_CODE.items()) + " END"


def _choice_case(column: str) -> str:
    return "CASE " + column + " " + " ".join(f"WHEN '{k}' THEN {c}" for k, c in CHOICE_CODE.items()) + " END"


def _outcome_case(column: str) -> str:
    return "CASE " + column + " " + " ".join(f"WHEN '{k}' THEN {c}" for k, c in OUTCOME_CODE.items()) + " ELSE -1 END"


_KINDS_SQL = ", ".join(f"'{k}'" for k in WORK_KINDS)
#: Each column as one buffer of binary values (annotation.core.columns).
_PAIRS_SQL = f"""
SELECT string_agg(int8send(p.id), ''), string_agg(int2send(({_kind_case("p.kind")})::int2), ''),
       string_agg(boolsend(p.state = 'complete'), ''), string_agg(int2send(({_outcome_case("pr.outcome")})::int2), ''),
       string_agg(float8send(coalesce(c.duration_s * 1000, 'NaN')::float8), '')
FROM annotation_pair p
LEFT JOIN annotation_preference pr ON pr.pair_id = p.id
LEFT JOIN annotation_clip c ON c.segment_id = p.segment_a_id
WHERE p.project_id = %s AND p.kind IN ({_KINDS_SQL})
"""
_PAIRS_TYPES = (">i8", ">i2", "?", ">i2", ">f8")
_ANSWERS_SQL = f"""
SELECT string_agg(int8send(j.id), ''), string_agg(int8send(j.pair_id), ''),
       string_agg(int8send(j.annotator_id::int8), ''), string_agg(int2send(({_choice_case("j.choice")})::int2), ''),
       string_agg(boolsend(j.left_is_a), ''), string_agg(int4send(coalesce(j.decision_ms, -1)::int4), ''),
       string_agg(timestamptz_send(j.created_at), '')
FROM annotation_judgement j JOIN annotation_pair p ON p.id = j.pair_id
WHERE p.project_id = %s AND p.kind IN ({_KINDS_SQL})
"""
_ANSWERS_TYPES = (">i8", ">i8", ">i8", ">i2", "?", ">i4", ">i8")


def _read_aggregated_pairs(*, project_id: int) -> tuple:
    p = aggregated_columns(_PAIRS_SQL, [project_id], _PAIRS_TYPES)
    return (p[0].astype(np.int64), p[1].astype(np.int8), p[2].astype(bool), p[3].astype(np.int8),
            p[4].astype(np.float64))  # fmt: skip


def _read_aggregated(*, project_id: int) -> tuple[tuple, tuple]:
    pairs = _read_aggregated_pairs(project_id=project_id)
    a = aggregated_columns(_ANSWERS_SQL, [project_id], _ANSWERS_TYPES)
    ms = a[5].astype(np.float64)
    ms[ms < 0] = np.nan
    answers = (a[0].astype(np.int64), a[1].astype(np.int64), a[2].astype(np.int64), a[3].astype(np.int8),
               a[4].astype(bool), ms, a[6].astype(np.int64) + PG_EPOCH_US)  # fmt: skip
    return pairs, answers


def _read_orm_pairs(*, project: Project) -> tuple:
    pair_rows = list(
        Pair.objects.filter(project=project, kind__in=WORK_KINDS).values_list(
            "id", "kind", "state", "preference__outcome", "segment_a__clip__duration_s"
        )
    )
    pairs = (
        np.array([r[0] for r in pair_rows], dtype=np.int64),
        np.array([KIND_CODE[r[1]] for r in pair_rows], dtype=np.int8),
        np.array([r[2] == Pair.State.COMPLETE for r in pair_rows], dtype=bool),
        np.array([OUTCOME_CODE.get(r[3], -1) for r in pair_rows], dtype=np.int8),
        np.array([np.nan if r[4] is None else r[4] * 1000 for r in pair_rows], dtype=np.float64),
    )
    return pairs


def _read_orm(*, project: Project) -> tuple[tuple, tuple]:
    """The same arrays through the ORM, for databases other than PostgreSQL (the SQLite demo)."""
    pairs = _read_orm_pairs(project=project)
    rows = list(
        Judgement.with_voided.filter(pair__project=project, pair__kind__in=WORK_KINDS).values_list(
            "id", "pair_id", "annotator_id", "choice", "left_is_a", "decision_ms", "created_at"
        )
    )
    answers = (
        np.array([r[0] for r in rows], dtype=np.int64),
        np.array([r[1] for r in rows], dtype=np.int64),
        np.array([r[2] for r in rows], dtype=np.int64),
        np.array([CHOICE_CODE[r[3]] for r in rows], dtype=np.int8),
        np.array([r[4] for r in rows], dtype=bool),
        np.array([np.nan if r[5] is None else r[5] for r in rows], dtype=np.float64),
        np.array([_epoch_us(r[6]) for r in rows], dtype=np.int64),
    )
    return pairs, answers


def _epoch_us(moment: datetime) -> int:
    delta = moment - datetime(1970, 1, 1, tzinfo=UTC)
    return (delta.days * 86_400 + delta.seconds) * US + delta.microseconds


def as_datetime(epoch_us: int) -> datetime:
    """An epoch-microsecond value of these arrays as an aware UTC datetime."""
    seconds, micro = divmod(int(epoch_us), US)
    return datetime.fromtimestamp(seconds, UTC).replace(microsecond=micro)


#: Every UTC offset in use is a multiple of 15 minutes, so local hours and days start on these.
_QUARTER_US = 15 * 60 * US


def local_buckets(created_us: np.ndarray, unit: str) -> tuple[np.ndarray, list]:
    """Each time's bucket in the current time zone, as Django's Trunc functions give it.

    ``unit``: "hour" (TruncHour: aware datetimes), "day" (TruncDay: aware local midnights) or
    "date" (TruncDate: dates). Returns (index per time into the sorted buckets, the buckets).
    Only the distinct quarter hours are converted in Python.
    """
    quarters, inverse = np.unique(np.asarray(created_us) // _QUARTER_US, return_inverse=True)
    zone = timezone.get_current_timezone()
    local = [as_datetime(q * _QUARTER_US).astimezone(zone) for q in quarters]
    if unit == "hour":
        keys: list = [t.replace(minute=0, second=0, microsecond=0) for t in local]
    elif unit == "day":
        keys = [t.replace(hour=0, minute=0, second=0, microsecond=0) for t in local]
    else:
        keys = [t.date() for t in local]
    buckets = sorted(set(keys))
    index = {b: i for i, b in enumerate(buckets)}
    per_quarter = np.array([index[k] for k in keys], dtype=np.int64)
    return per_quarter[inverse.reshape(-1)], buckets
