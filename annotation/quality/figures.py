"""A project's quality figures: agreement on the overlap set, Dawid-Skene against majority, throughput, activity."""

from datetime import date, datetime, timedelta
from itertools import groupby

import numpy as np
from django.db import connection
from django.db.models import Count, Max, Min, Q, Sum
from django.db.models.functions import TruncDate, TruncDay, TruncHour
from django.utils import timezone

from annotation import crowd
from annotation.labeling.rules import CODE
from annotation.labeling.selectors import crowd_judgements
from annotation.labeling.sql import COUNTED
from annotation.models import Choice, Judgement, Pair, Preference, Project

#: The layout of project_quality_compute's dict; a stored snapshot of another version is recomputed.
#: 2: methods.label_error.
SNAPSHOT_VERSION = 2
#: Pair kinds whose judgements are the annotators' work (gold pairs are qualification only).
WORK_KINDS = (Pair.Kind.PRODUCTION, Pair.Kind.OVERLAP, Pair.Kind.HONEYPOT)
#: Bootstrap of the project-wide alpha: resamples of the overlap pairs, and the seed.
BOOTSTRAP_RESAMPLES = 1000
BOOTSTRAP_SEED = 2017
#: Alpha over time in blocks of this many overlap answers: the smallest size that gives at most MAX_BLOCKS.
BLOCK_SIZES = (25, 50, 100, 250, 500, 1000, 2500, 5000, 10000, 25000)
MAX_BLOCKS = 40
#: A pause between two judgements longer than this is a break: it does not count as working time.
BREAK_SECONDS = 600
#: Throughput is shown per hour while the project's judgements span at most this many days, else per day.
HOURLY_UP_TO_DAYS = 3

#: A noise setting is suggested from the labels' estimated error once this many labelled pairs have 2+ answers.
MIN_MULTI_ANSWER_PAIRS = 20
#: The suggestion's bounds: at least a little slack for unseen mistakes, at most half the answers random.
MIN_SUGGESTED_NOISE = 0.02
MAX_SUGGESTED_NOISE = 0.5


def project_judgement_count(*, project: Project) -> int:
    """Judgements on the project's work pairs (the sum of the pairs' vote counters: no scan of judgements)."""
    return Pair.objects.filter(project=project, kind__in=WORK_KINDS).aggregate(n=Sum("votes"))["n"] or 0


def project_progress(*, project: Project) -> dict:
    """Pairs complete and open per kind, votes cast and outstanding, in one aggregate over the pairs."""
    rows = (
        Pair.objects.filter(project=project, kind__in=WORK_KINDS)
        .values("kind")
        .annotate(
            pairs=Count("id"),
            complete=Count("id", filter=Q(state=Pair.State.COMPLETE)),
            votes=Sum("votes"),
            outstanding=Sum("remaining", filter=Q(state=Pair.State.OPEN)),
        )
    )
    kinds = {k: {"pairs": 0, "complete": 0, "votes": 0, "outstanding": 0} for k in WORK_KINDS}
    for row in rows:
        kinds[row["kind"]] = {key: row[key] or 0 for key in ("pairs", "complete", "votes", "outstanding")}
    total = {key: sum(k[key] for k in kinds.values()) for key in ("pairs", "complete", "votes", "outstanding")}
    return {"kinds": kinds, **total}


def project_quality_compute(*, project: Project) -> dict:
    """Every figure that reads all of a project's judgements, as a JSON-ready dict (see module docstring)."""
    annotators = _annotator_activity(project=project)
    overlap = overlap_agreement(project=project)
    crowd_figures = crowd_comparison(project=project)
    for uid, figures in overlap.pop("per_annotator").items():
        annotators.setdefault(uid, _empty_activity()).update(figures)
    for uid, figures in crowd_figures.pop("per_annotator").items():
        annotators.setdefault(uid, _empty_activity()).update(figures)
    return {
        "version": SNAPSHOT_VERSION,
        "alpha": overlap,
        "annotators": annotators,
        "throughput": throughput(project=project),
        "choices": choice_distribution(project=project),
        "methods": crowd_figures,
    }


def overlap_agreement(*, project: Project) -> dict:
    """Alpha on the overlap set: project-wide with a bootstrap interval, over time, and per annotator.

    Over time, each point is *windowed*: the overlap pairs that got their last answer in that
    day (or block of N overlap answers), with all their answers. ``cumulative`` beside it is
    alpha on every overlap answer given up to the end of the window.
    """
    rows = list(
        Judgement.objects.filter(pair__project=project, pair__kind=Pair.Kind.OVERLAP)
        .annotate(day=TruncDate("created_at"))
        .order_by("created_at", "id")
        .values_list("pair_id", "annotator_id", "choice", "day")
    )
    empty = {"value": None, "ci": None, "units": 0, "answers": 0, "missing": 0, "by_day": [], "by_block": [],
             "block_size": None, "per_annotator": {}, "resamples": BOOTSTRAP_RESAMPLES, "seed": BOOTSTRAP_SEED}  # fmt: skip
    if not rows:
        return empty
    pair_ids = np.array([r[0] for r in rows], dtype=np.int64)
    annotator_ids = np.array([r[1] for r in rows], dtype=np.int64)
    codes = np.array([CODE.get(r[2], -1) for r in rows], dtype=np.int64)
    days = [r[3] for r in rows]
    valid = codes >= 0
    unit_ids, units = np.unique(pair_ids, return_inverse=True)
    worker_ids, workers = np.unique(annotator_ids, return_inverse=True)
    n_units, n_workers = len(unit_ids), len(worker_ids)
    u, w, lab = units[valid], workers[valid], codes[valid]
    counts = crowd.value_counts(units=u, labels=lab, n_units=n_units)
    value = crowd.alpha_nominal(counts)
    ci = crowd.alpha_bootstrap(counts, rng=np.random.default_rng(BOOTSTRAP_SEED), n_resamples=BOOTSTRAP_RESAMPLES)
    without = crowd.alpha_without_each(units=u, workers=w, labels=lab, n_units=n_units, n_workers=n_workers)
    agreed, compared = crowd.loo_majority_agreement(
        units=u, workers=w, labels=lab, n_units=n_units, n_workers=n_workers
    )
    answers = np.bincount(w, minlength=n_workers)
    per_annotator = {
        str(int(worker_ids[i])): {
            "overlap_answers": int(answers[i]),
            "alpha_without": None if np.isnan(without[i]) else float(without[i]),
            "overlap_agreed": int(agreed[i]),
            "overlap_compared": int(compared[i]),
        }
        for i in range(n_workers)
    }
    block_size, by_block = _alpha_by_block(units=u, labels=lab, n_units=n_units)
    return {
        **empty,
        "value": value,
        "ci": list(ci) if ci else None,
        "units": int(((counts.sum(axis=1)) >= 2).sum()),
        "answers": int(valid.sum()),
        "missing": int((~valid).sum()),
        "by_day": _alpha_by_day(
            units=u, labels=lab, days=[d for d, ok in zip(days, valid, strict=True) if ok], n_units=n_units
        ),
        "by_block": by_block,
        "block_size": block_size,
        "per_annotator": per_annotator,
    }


def _alpha_windows(*, units: np.ndarray, labels: np.ndarray, window: np.ndarray, n_units: int) -> list[dict]:
    """Alpha per window (windowed by each unit's last answer) and cumulatively; ``window`` is non-decreasing."""
    last = np.full(n_units, -1, dtype=np.int64)
    np.maximum.at(last, units, np.arange(len(units)))
    unit_window = np.where(last >= 0, window[np.maximum(last, 0)], -1)
    cumulative = np.zeros((n_units, crowd.N_VALUES), dtype=np.int64)
    points = []
    for k in range(int(window.max()) + 1 if len(window) else 0):
        inside = window == k
        np.add.at(cumulative, (units[inside], labels[inside]), 1)
        in_window = unit_window[units] == k
        counts = crowd.value_counts(units=units[in_window], labels=labels[in_window], n_units=n_units)
        points.append(
            {
                "alpha": crowd.alpha_nominal(counts),
                "units": int((counts.sum(axis=1) >= 2).sum()),
                "answers": int(inside.sum()),
                "cumulative": crowd.alpha_nominal(cumulative),
                "cumulative_answers": int(cumulative.sum()),
            }
        )
    return points


def _alpha_by_block(*, units: np.ndarray, labels: np.ndarray, n_units: int) -> tuple[int | None, list[dict]]:
    if len(units) == 0:
        return None, []
    size = next((s for s in BLOCK_SIZES if len(units) / s <= MAX_BLOCKS), BLOCK_SIZES[-1])
    points = _alpha_windows(units=units, labels=labels, window=np.arange(len(units)) // size, n_units=n_units)
    for k, point in enumerate(points):
        point["label"] = f"{k * size + 1}–{k * size + point['answers']}"
        point["end"] = k * size + point["answers"]
    return size, points


def _alpha_by_day(*, units: np.ndarray, labels: np.ndarray, days: list[date], n_units: int) -> list[dict]:
    if not days:
        return []
    uniq = sorted(set(days))
    index = {d: i for i, d in enumerate(uniq)}
    points = _alpha_windows(units=units, labels=labels, window=np.array([index[d] for d in days]), n_units=n_units)
    for d, point in zip(uniq, points, strict=True):
        point["label"] = d.isoformat()
    return points


def crowd_comparison(*, project: Project) -> dict:
    """Dawid-Skene against majority vote on the project's complete pairs, and per annotator.

    Per annotator: agreement with the majority of the *other* answers on the same pair, and
    Dawid-Skene's estimate of their accuracy (their confusion matrix's diagonal, weighted by
    the class priors). Pairs whose majority is can't tell are left out: both methods keep
    them incomparable.
    """
    pair_ids, annotator_ids, units, workers, labels = crowd_judgements(project=project)
    out = {
        "compared": 0,
        "same": 0,
        "differ": 0,
        "ties_resolved": 0,
        "agreement": None,
        "iterations": 0,
        "per_annotator": {},
        "label_error": dict(NO_LABEL_ERROR),
    }
    if len(pair_ids) == 0:
        return out
    n_units, n_workers = len(pair_ids), len(annotator_ids)
    agreed, compared = crowd.loo_majority_agreement(
        units=units, workers=workers, labels=labels, n_units=n_units, n_workers=n_workers
    )
    fit = crowd.dawid_skene(units=units, workers=workers, labels=labels, n_units=n_units, n_workers=n_workers)
    accuracy = np.einsum("wkk,k->w", fit.confusion, fit.priors)
    out["per_annotator"] = {
        str(int(annotator_ids[i])): {
            "agreed": int(agreed[i]),
            "compared": int(compared[i]),
            "ds_accuracy": float(accuracy[i]),
        }
        for i in range(n_workers)
    }
    incomparable = set(
        Preference.objects.filter(pair__project=project, outcome=Preference.Outcome.INCOMPARABLE).values_list(
            "pair_id", flat=True
        )
    )
    out["label_error"] = label_error(project=project, pair_ids=pair_ids, units=units, posteriors=fit.posteriors)
    keep = ~np.isin(pair_ids, np.fromiter(incomparable, dtype=np.int64, count=len(incomparable)))
    majority = crowd.majority_labels(crowd.value_counts(units=units, labels=labels, n_units=n_units))[keep]
    ds = fit.labels[keep]
    same = int((majority == ds).sum())
    out.update(
        compared=int(keep.sum()),
        same=same,
        differ=int(keep.sum()) - same,
        ties_resolved=int(((majority < 0) & (ds >= 0)).sum()),
        agreement=same / int(keep.sum()) if keep.any() else None,
        iterations=fit.iterations,
        labels={v: int((ds == i).sum()) for i, v in enumerate(crowd.VALUES)},
        majority_labels={
            **{v: int((majority == i).sum()) for i, v in enumerate(crowd.VALUES)},
            "tie": int((majority < 0).sum()),
        },
    )
    return out


#: label_error's figures for a project without A/B labels.
NO_LABEL_ERROR = {"pairs": 0, "multi_answer_pairs": 0, "error": None, "suggested_noise": None}


def label_error(*, project: Project, pair_ids: np.ndarray, units: np.ndarray, posteriors: np.ndarray) -> dict:
    """How often the project's A/B labels are wrong, by Dawid-Skene's posteriors: the noise a reward model should assume.

    For each complete pair whose stored outcome is A or B (what training reads), the chance that
    outcome is wrong is 1 - posterior(outcome). Their mean is the labels' error rate e; a
    preference model that assumes a share ``noise`` of random answers is wrong on noise / 2 of
    them, so the matching setting is noise = 2e (``suggested_noise``). Only pairs with two or
    more answers tell anything about errors: with one answer each, Dawid-Skene cannot see
    disagreement, and no noise is suggested below MIN_MULTI_ANSWER_PAIRS such pairs.
    """
    outcome_code = {Preference.Outcome.A: 0, Preference.Outcome.B: 1}
    outcomes = dict(
        Preference.objects.filter(pair__project=project, outcome__in=list(outcome_code)).values_list(
            "pair_id", "outcome"
        )
    )
    answers = np.bincount(units, minlength=len(pair_ids))
    rows = [(i, outcome_code[outcomes[int(pid)]]) for i, pid in enumerate(pair_ids) if int(pid) in outcomes]
    if not rows:
        return dict(NO_LABEL_ERROR)
    index, code = (np.array(c, dtype=np.int64) for c in zip(*rows, strict=True))
    error = float(np.mean(1.0 - posteriors[index, code]))
    multi = int((answers[index] >= 2).sum())
    suggested = None
    if multi >= MIN_MULTI_ANSWER_PAIRS:
        suggested = round(min(MAX_SUGGESTED_NOISE, max(MIN_SUGGESTED_NOISE, 2 * error)), 2)
    return {"pairs": len(rows), "multi_answer_pairs": multi, "error": error, "suggested_noise": suggested}


def throughput(*, project: Project) -> dict:
    """Judgements per hour (short projects) or per day, with empty buckets filled in."""
    work = Judgement.objects.filter(pair__project=project, pair__kind__in=WORK_KINDS)
    span = work.aggregate(first=Min("created_at"), last=Max("created_at"))
    if span["first"] is None:
        return {"bucket": "day", "points": []}
    hourly = span["last"] - span["first"] <= timedelta(days=HOURLY_UP_TO_DAYS)
    trunc = TruncHour if hourly else TruncDay
    rows = dict(work.annotate(t=trunc("created_at")).values("t").annotate(n=Count("id")).values_list("t", "n"))
    step = timedelta(hours=1) if hourly else timedelta(days=1)
    start = min(rows)
    points = []
    t = start
    while t <= max(rows):
        points.append({"t": t.isoformat(), "n": rows.get(t, 0)})
        t += step
    return {"bucket": "hour" if hourly else "day", "points": points}


def choice_distribution(*, project: Project) -> dict:
    """Answers by choice (segment terms) and by screen side, over the work pairs."""
    rows = (
        Judgement.objects.filter(pair__project=project, pair__kind__in=WORK_KINDS)
        .values("choice", "left_is_a")
        .annotate(n=Count("id"))
    )
    out = dict.fromkeys([*Choice.values, "left", "right"], 0)
    for row in rows:
        out[row["choice"]] += row["n"]
        if row["choice"] in (Choice.A, Choice.B):
            out["left" if (row["choice"] == Choice.A) == row["left_is_a"] else "right"] += row["n"]
    return out


def _empty_activity() -> dict:
    return {"judgements": 0, "a": 0, "b": 0, "equal": 0, "cant_tell": 0, "left": 0, "timed": 0, "too_fast": 0,
            "median_ms": None, "active_s": 0.0, "first_at": None, "last_at": None}  # fmt: skip


_ACTIVITY_SQL = f"""
WITH j AS (
    SELECT j.annotator_id AS uid, j.choice, j.left_is_a, j.decision_ms, j.created_at, c.duration_s,
           j.created_at - lag(j.created_at) OVER (PARTITION BY j.annotator_id ORDER BY j.created_at, j.id) AS gap
    FROM annotation_judgement j
    JOIN annotation_pair p ON p.id = j.pair_id
    LEFT JOIN annotation_clip c ON c.segment_id = p.segment_a_id
    WHERE p.project_id = %(project)s AND p.kind = ANY(%(kinds)s) AND {COUNTED.format(j="j")}
)
SELECT uid, count(*),
       count(*) FILTER (WHERE choice = 'a'), count(*) FILTER (WHERE choice = 'b'),
       count(*) FILTER (WHERE choice = 'equal'), count(*) FILTER (WHERE choice = 'cant_tell'),
       count(*) FILTER (WHERE (choice = 'a' AND left_is_a) OR (choice = 'b' AND NOT left_is_a)),
       count(decision_ms),
       count(*) FILTER (WHERE decision_ms < duration_s * 1000),
       percentile_cont(0.5) WITHIN GROUP (ORDER BY decision_ms),
       sum(CASE WHEN gap IS NULL OR gap > make_interval(secs => %(brk)s) THEN coalesce(decision_ms, 0) / 1000.0
                ELSE extract(epoch FROM gap) END),
       min(created_at), max(created_at)
FROM j GROUP BY uid
"""
_ACTIVITY_KEYS = (
    "judgements",
    "a",
    "b",
    "equal",
    "cant_tell",
    "left",
    "timed",
    "too_fast",
    "median_ms",
    "active_s",
    "first_at",
    "last_at",
)


def _annotator_activity(*, project: Project) -> dict[str, dict]:
    """Per annotator: answers by choice and side, decision times, answers faster than the clips, working time."""
    if connection.vendor == "postgresql":
        with connection.cursor() as cur:
            cur.execute(_ACTIVITY_SQL, {"project": project.pk, "kinds": list(WORK_KINDS), "brk": BREAK_SECONDS})
            rows = cur.fetchall()
    else:
        rows = _annotator_activity_rows_portable(project=project)
    out = {}
    for uid, *values in rows:
        figures = dict(zip(_ACTIVITY_KEYS, values, strict=True))
        figures["median_ms"] = None if figures["median_ms"] is None else float(figures["median_ms"])
        figures["active_s"] = float(figures["active_s"] or 0)
        figures["first_at"] = figures["first_at"].isoformat() if figures["first_at"] else None
        figures["last_at"] = figures["last_at"].isoformat() if figures["last_at"] else None
        out[str(uid)] = figures
    return out


def _annotator_activity_rows_portable(*, project: Project) -> list[tuple]:
    """The rows of _ACTIVITY_SQL computed in numpy, for databases without its functions (the SQLite demo)."""
    rows = list(
        Judgement.objects.filter(pair__project=project, pair__kind__in=WORK_KINDS)
        .order_by("annotator_id", "created_at", "id")
        .values_list(
            "annotator_id", "choice", "left_is_a", "decision_ms", "created_at", "pair__segment_a__clip__duration_s"
        )
    )
    out = []
    for uid, group in groupby(rows, key=lambda r: r[0]):
        mine = list(group)
        choice = np.array([r[1] for r in mine])
        left_is_a = np.array([r[2] for r in mine])
        ms = np.array([np.nan if r[3] is None else r[3] for r in mine], dtype=float)
        duration = np.array([np.nan if r[5] is None else r[5] for r in mine], dtype=float)
        times = [r[4] for r in mine]
        gaps = [None] + [(b - a).total_seconds() for a, b in zip(times, times[1:], strict=False)]
        active = sum(
            (0 if np.isnan(m) else m / 1000) if g is None or g > BREAK_SECONDS else g
            for g, m in zip(gaps, ms, strict=True)
        )
        out.append(
            (uid, len(mine), *(int((choice == c).sum()) for c in Choice.values),
             int((((choice == "a") & left_is_a) | ((choice == "b") & ~left_is_a)).sum()),
             int((~np.isnan(ms)).sum()), int((ms < duration * 1000).sum()),
             None if np.isnan(ms).all() else float(np.nanmedian(ms)), active, times[0], times[-1])
        )  # fmt: skip
    return out


def parse_time(value: str | None) -> datetime | None:
    """An ISO timestamp from a snapshot, as an aware datetime."""
    if not value:
        return None
    parsed = datetime.fromisoformat(value)
    return parsed if timezone.is_aware(parsed) else timezone.make_aware(parsed)
