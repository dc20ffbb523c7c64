"""Reads of pairs, queries and judgements, for the ML API and the quality figures."""

from datetime import datetime

import numpy as np
from django.db import connection
from django.db.models import Exists, OuterRef, QuerySet

from annotation.core.columns import aggregated_columns
from annotation.labeling.rules import SERVED_KINDS
from annotation.labeling.sql import COUNTED
from annotation.models import (
    Clip,
    Judgement,
    JudgementVoid,
    Pair,
    Project,
)


def crowd_judgements(*, project: Project) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The A/B/equal answers on a project's complete production and overlap pairs, coded for annotation.crowd.

    Returns (pair_ids, annotator_ids, units, workers, labels): pair and annotator ids in unit and
    worker order, and per answer its unit index, worker index and value code. On PostgreSQL one
    aggregated round trip (annotation.core.columns) and the few voided ids, dropped in numpy: a
    NOT EXISTS on the voids, planned as a nested loop over an empty table, took 2 s of 4 at 2
    million answers.
    """
    where = """p.project_id = %s AND p.kind IN ('production', 'overlap') AND p.state = 'complete'
               AND j.choice IN ('a', 'b', 'equal')"""
    code = "CASE j.choice WHEN 'a' THEN 0 WHEN 'b' THEN 1 ELSE 2 END"
    if connection.vendor == "postgresql":
        ids, pairs, annotators, labels = aggregated_columns(
            f"""SELECT string_agg(int8send(j.id), ''), string_agg(int8send(j.pair_id), ''),
                       string_agg(int8send(j.annotator_id::int8), ''), string_agg(int2send(({code})::int2), '')
                FROM annotation_judgement j JOIN annotation_pair p ON p.id = j.pair_id WHERE {where}""",
            [project.pk],
            (">i8", ">i8", ">i8", ">i2"),
        )
        voided = np.fromiter(
            JudgementVoid.objects.filter(judgement__pair__project=project).values_list("judgement_id", flat=True),
            dtype=np.int64,
        )
        keep = ~np.isin(ids, voided)
        rows = np.stack([pairs[keep], annotators[keep], labels[keep]], axis=1).astype(np.int64)
    else:
        with connection.cursor() as cur:
            cur.execute(
                f"""SELECT j.pair_id, j.annotator_id, {code}
                    FROM annotation_judgement j JOIN annotation_pair p ON p.id = j.pair_id
                    WHERE {where} AND {COUNTED.format(j="j")}""",
                [project.pk],
            )
            rows = np.array(cur.fetchall(), dtype=np.int64).reshape(-1, 3)
    pair_ids, units = np.unique(rows[:, 0], return_inverse=True)
    annotator_ids, workers = np.unique(rows[:, 1], return_inverse=True)
    return pair_ids, annotator_ids, units.astype(np.int64), workers.astype(np.int64), rows[:, 2]


def pairs_of(*, project: Project, state: str | None = None, kind: str | None = None) -> QuerySet[Pair]:
    """A project's pairs (gold pairs never: their answers stay secret), by id."""
    qs = Pair.objects.filter(project=project).exclude(kind=Pair.Kind.GOLD).select_related("preference")
    if state:
        qs = qs.filter(state=state)
    if kind:
        qs = qs.filter(kind=kind)
    return qs.order_by("id")


def judgements_of(
    *, project: Project, pair_id: int | None = None, created_after: datetime | None = None
) -> QuerySet[Judgement]:
    """A project's judgements (never on gold pairs), oldest first."""
    qs = Judgement.objects.filter(pair__project=project).exclude(pair__kind=Pair.Kind.GOLD)
    if pair_id is not None:
        qs = qs.filter(pair_id=pair_id)
    if created_after is not None:
        qs = qs.filter(created_at__gt=created_after)
    return qs.order_by("created_at", "id")


def queries_next(*, project: Project) -> QuerySet[Pair]:
    """The open pairs annotators will be served next, in serving order (priority from active selection first)."""
    ready = Clip.objects.filter(status=Clip.Status.READY)
    return (
        Pair.objects.filter(project=project, state=Pair.State.OPEN, kind__in=SERVED_KINDS)
        .exclude(kind=Pair.Kind.HONEYPOT)
        .filter(
            Exists(ready.filter(segment_id=OuterRef("segment_a_id"))),
            Exists(ready.filter(segment_id=OuterRef("segment_b_id"))),
        )
        .order_by("-priority", "kind_rank", "remaining", "id")
    )
