"""A project's quality figures: agreement on the overlap set, Dawid-Skene against majority, throughput, activity."""

from datetime import datetime, timedelta
from typing import NamedTuple

import numpy as np
from django.db.models import Count, Q, Sum
from django.utils import timezone

from annotation import crowd
from annotation.models import Choice, Pair, Preference, Project
from annotation.quality.answers import (
    CHOICE_CODE,
    KIND_CODE,
    OUTCOME_CODE,
    US,
    WORK_KINDS,
    WorkAnswers,
    as_datetime,
    local_buckets,
    work_answers,
)

#: The layout of project_quality_compute's dict; a stored snapshot of another version is recomputed.
#: 2: methods.label_error.
SNAPSHOT_VERSION = 2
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


def project_quality_compute(
    *, project: Project, answers: WorkAnswers | None = None, fit: crowd.DawidSkeneResult | None = None
) -> dict:
    """Every figure that reads all of a project's judgements, as a JSON-ready dict, from one read of them.

    ``answers`` and ``fit`` (Dawid-Skene on ``crowd_answers(answers)``) when the caller has them already.
    """
    answers = work_answers(project=project) if answers is None else answers
    annotators = annotator_activity(answers)
    overlap = overlap_agreement(answers)
    crowd_figures = crowd_comparison(answers, fit=fit)
    for uid, figures in overlap.pop("per_annotator").items():
        annotators.setdefault(uid, _empty_activity()).update(figures)
    for uid, figures in crowd_figures.pop("per_annotator").items():
        annotators.setdefault(uid, _empty_activity()).update(figures)
    return {
        "version": SNAPSHOT_VERSION,
        "alpha": overlap,
        "annotators": annotators,
        "throughput": throughput(answers),
        "choices": choice_distribution(answers),
        "methods": crowd_figures,
    }


def overlap_agreement(answers: WorkAnswers) -> dict:
    """Alpha on the overlap set: project-wide with a bootstrap interval, over time, and per annotator.

    Over time, each point is *windowed*: the overlap pairs that got their last answer in that
    day (or block of N overlap answers), with all their answers. ``cumulative`` beside it is
    alpha on every overlap answer given up to the end of the window. Can't-tell answers are
    missing values.
    """
    empty = {"value": None, "ci": None, "units": 0, "answers": 0, "missing": 0, "by_day": [], "by_block": [],
             "block_size": None, "per_annotator": {}, "resamples": BOOTSTRAP_RESAMPLES, "seed": BOOTSTRAP_SEED}  # fmt: skip
    overlap = answers.kind() == KIND_CODE[Pair.Kind.OVERLAP]
    if not overlap.any():
        return empty
    codes = answers.choice[overlap].astype(np.int64)
    valid = codes < crowd.N_VALUES  # a, b, equal; can't tell is missing
    _, units = np.unique(answers.pair[overlap], return_inverse=True)
    worker_ids, workers = np.unique(answers.annotator_ids[overlap], return_inverse=True)
    n_units, n_workers = int(units.max()) + 1, len(worker_ids)
    u, w, lab = units[valid], workers[valid], codes[valid]
    counts = crowd.value_counts(units=u, labels=lab, n_units=n_units)
    value = crowd.alpha_nominal(counts)
    ci = crowd.alpha_bootstrap(counts, rng=np.random.default_rng(BOOTSTRAP_SEED), n_resamples=BOOTSTRAP_RESAMPLES)
    without = crowd.alpha_without_each(units=u, workers=w, labels=lab, n_units=n_units, n_workers=n_workers)
    agreed, compared = crowd.loo_majority_agreement(
        units=u, workers=w, labels=lab, n_units=n_units, n_workers=n_workers
    )
    n_answers = np.bincount(w, minlength=n_workers)
    per_annotator = {
        str(int(worker_ids[i])): {
            "overlap_answers": int(n_answers[i]),
            "alpha_without": None if np.isnan(without[i]) else float(without[i]),
            "overlap_agreed": int(agreed[i]),
            "overlap_compared": int(compared[i]),
        }
        for i in range(n_workers)
    }
    block_size, by_block = _alpha_by_block(units=u, labels=lab, n_units=n_units)
    day, days = local_buckets(answers.created_us[overlap][valid], "date")
    return {
        **empty,
        "value": value,
        "ci": list(ci) if ci else None,
        "units": int(((counts.sum(axis=1)) >= 2).sum()),
        "answers": int(valid.sum()),
        "missing": int((~valid).sum()),
        "by_day": _alpha_by_day(units=u, labels=lab, day=day, days=days, n_units=n_units),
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


def _alpha_by_day(*, units: np.ndarray, labels: np.ndarray, day: np.ndarray, days: list, n_units: int) -> list[dict]:
    if len(day) == 0:
        return []
    points = _alpha_windows(units=units, labels=labels, window=day, n_units=n_units)
    for d, point in zip(days, points, strict=True):
        point["label"] = d.isoformat()
    return points


class CrowdAnswers(NamedTuple):
    """The answers the crowd model sees: A/B/equal on complete production and overlap pairs."""

    #: (n_units,) index into the answers' pair arrays, and (n_workers,) annotator ids.
    pairs: np.ndarray
    annotator_ids: np.ndarray
    #: (n,) per answer: unit index, worker index, value code.
    units: np.ndarray
    workers: np.ndarray
    labels: np.ndarray


def crowd_answers(answers: WorkAnswers) -> CrowdAnswers:
    """The subset of the answers Dawid-Skene and the leave-one-out majority are computed on."""
    kind = answers.kind()
    used = (
        ((kind == KIND_CODE[Pair.Kind.PRODUCTION]) | (kind == KIND_CODE[Pair.Kind.OVERLAP]))
        & answers.pair_complete[answers.pair]
        & (answers.choice < crowd.N_VALUES)
    )
    pairs, units = np.unique(answers.pair[used], return_inverse=True)
    annotator_ids, workers = np.unique(answers.annotator_ids[used], return_inverse=True)
    return CrowdAnswers(pairs, annotator_ids, units.astype(np.int64), workers.astype(np.int64),
                        answers.choice[used].astype(np.int64))  # fmt: skip


class CrowdStart(NamedTuple):
    """An earlier Dawid-Skene fit of a project, by annotator: where the next refresh's EM starts."""

    #: (w,) sorted user ids; (w, K, K) their confusion matrices; (K,) the class priors.
    annotator_ids: np.ndarray
    confusion: np.ndarray
    priors: np.ndarray

    @classmethod
    def of(cls, subset: CrowdAnswers, fit: crowd.DawidSkeneResult) -> "CrowdStart":
        return cls(subset.annotator_ids.astype(np.int64), fit.confusion, fit.priors)

    def for_annotators(self, annotator_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(confusion, priors) for these annotators (sorted ids); one new since the fit gets the others' mean."""
        at = np.minimum(np.searchsorted(self.annotator_ids, annotator_ids), len(self.annotator_ids) - 1)
        known = self.annotator_ids[at] == annotator_ids
        confusion = np.where(known[:, None, None], self.confusion[at], self.confusion.mean(axis=0))
        return confusion, self.priors


def crowd_fit(subset: CrowdAnswers, *, start: CrowdStart | None = None) -> crowd.DawidSkeneResult:
    """Dawid-Skene on the crowd subset; from an earlier fit of the same project when given (a warm start)."""
    warm = start.for_annotators(subset.annotator_ids) if start is not None and len(start.annotator_ids) else None
    return crowd.dawid_skene(units=subset.units, workers=subset.workers, labels=subset.labels,
                             n_units=len(subset.pairs), n_workers=len(subset.annotator_ids), start=warm)  # fmt: skip


def crowd_comparison(answers: WorkAnswers, *, fit: crowd.DawidSkeneResult | None = None) -> dict:
    """Dawid-Skene against majority vote on the project's complete production and overlap pairs, and per annotator.

    Per annotator: agreement with the majority of the *other* answers on the same pair, and
    Dawid-Skene's estimate of their accuracy (their confusion matrix's diagonal, weighted by
    the class priors). Pairs whose majority is can't tell are left out: both methods keep
    them incomparable. ``fit``: Dawid-Skene on ``crowd_answers(answers)``, when the caller has it.
    """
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
    subset = crowd_answers(answers)
    if len(subset.labels) == 0:
        return out
    pairs, annotator_ids, units, workers, labels = subset
    n_units, n_workers = len(pairs), len(annotator_ids)
    agreed, compared = crowd.loo_majority_agreement(
        units=units, workers=workers, labels=labels, n_units=n_units, n_workers=n_workers
    )
    fit = crowd_fit(subset) if fit is None else fit
    accuracy = np.einsum("wkk,k->w", fit.confusion, fit.priors)
    out["per_annotator"] = {
        str(int(annotator_ids[i])): {
            "agreed": int(agreed[i]),
            "compared": int(compared[i]),
            "ds_accuracy": float(accuracy[i]),
        }
        for i in range(n_workers)
    }
    outcome = answers.pair_outcome[pairs]
    out["label_error"] = label_error(outcome=outcome, units=units, posteriors=fit.posteriors)
    keep = outcome != OUTCOME_CODE[Preference.Outcome.INCOMPARABLE]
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


def label_error(*, outcome: np.ndarray, units: np.ndarray, posteriors: np.ndarray) -> dict:
    """How often the project's A/B labels are wrong, by Dawid-Skene's posteriors: the noise a reward model should assume.

    For each complete pair whose stored outcome is A or B (what training reads), the chance that
    outcome is wrong is 1 - posterior(outcome). Their mean is the labels' error rate e; a
    preference model that assumes a share ``noise`` of random answers is wrong on noise / 2 of
    them, so the matching setting is noise = 2e (``suggested_noise``). Only pairs with two or
    more answers tell anything about errors: with one answer each, Dawid-Skene cannot see
    disagreement, and no noise is suggested below MIN_MULTI_ANSWER_PAIRS such pairs.
    """
    ab = (outcome == OUTCOME_CODE[Preference.Outcome.A]) | (outcome == OUTCOME_CODE[Preference.Outcome.B])
    if not ab.any():
        return dict(NO_LABEL_ERROR)
    index = np.flatnonzero(ab)
    code = np.where(outcome[index] == OUTCOME_CODE[Preference.Outcome.A], 0, 1)
    error = float(np.mean(1.0 - posteriors[index, code]))
    answers = np.bincount(units, minlength=len(outcome))
    multi = int((answers[index] >= 2).sum())
    suggested = None
    if multi >= MIN_MULTI_ANSWER_PAIRS:
        suggested = round(min(MAX_SUGGESTED_NOISE, max(MIN_SUGGESTED_NOISE, 2 * error)), 2)
    return {"pairs": len(index), "multi_answer_pairs": multi, "error": error, "suggested_noise": suggested}


def throughput(answers: WorkAnswers) -> dict:
    """Judgements per hour (short projects) or per day, with empty buckets filled in."""
    if len(answers) == 0:
        return {"bucket": "day", "points": []}
    created = answers.created_us
    hourly = int(created.max() - created.min()) <= HOURLY_UP_TO_DAYS * 86_400 * US
    bucket, starts = local_buckets(created, "hour" if hourly else "day")
    rows = dict(zip(starts, np.bincount(bucket, minlength=len(starts)).tolist(), strict=True))
    step = timedelta(hours=1) if hourly else timedelta(days=1)
    points = []
    t = starts[0]
    while t <= starts[-1]:
        points.append({"t": t.isoformat(), "n": rows.get(t, 0)})
        t += step
    return {"bucket": "hour" if hourly else "day", "points": points}


def choice_distribution(answers: WorkAnswers) -> dict:
    """Answers by choice (segment terms) and by screen side, over the work pairs."""
    by_code = np.bincount(answers.choice.astype(np.int64), minlength=len(CHOICE_CODE))
    out = {choice: int(by_code[code]) for choice, code in CHOICE_CODE.items()}
    a, b = answers.choice == CHOICE_CODE[Choice.A], answers.choice == CHOICE_CODE[Choice.B]
    out["left"] = int(((a & answers.left_is_a) | (b & ~answers.left_is_a)).sum())
    out["right"] = int(((a & ~answers.left_is_a) | (b & answers.left_is_a)).sum())
    return out


def _empty_activity() -> dict:
    return {"judgements": 0, "a": 0, "b": 0, "equal": 0, "cant_tell": 0, "left": 0, "timed": 0, "too_fast": 0,
            "median_ms": None, "active_s": 0.0, "first_at": None, "last_at": None}  # fmt: skip


def annotator_activity(answers: WorkAnswers) -> dict[str, dict]:
    """Per annotator: answers by choice and side, decision times, answers faster than the clips, working time.

    Working time: the gaps between an annotator's consecutive answers, a gap over BREAK_SECONDS
    (and the first answer) counting as that answer's decision time instead. The median decision
    time interpolates between the two middle values (SQL's percentile_cont(0.5)).
    """
    if len(answers) == 0:
        return {}
    annotator_ids, who = np.unique(answers.annotator_ids, return_inverse=True)
    n = len(annotator_ids)

    def per(mask: np.ndarray) -> np.ndarray:
        return np.bincount(who, weights=mask, minlength=n).astype(np.int64)

    choice, left_is_a, ms = answers.choice, answers.left_is_a, answers.decision_ms
    a, b = choice == CHOICE_CODE[Choice.A], choice == CHOICE_CODE[Choice.B]
    timed = ~np.isnan(ms)
    with np.errstate(invalid="ignore"):
        too_fast = ms < answers.pair_duration_ms[answers.pair]
    # Working time, over each annotator's answers in time order (the arrays are in time order already).
    order = np.argsort(who, kind="stable")
    created, mine = answers.created_us[order], who[order]
    gap_s = np.diff(created, prepend=created[:1]) / US
    starts = np.r_[True, mine[1:] != mine[:-1]]
    own_time = np.where(timed[order], ms[order], 0.0) / 1000
    active = np.where(starts | (gap_s > BREAK_SECONDS), own_time, gap_s)
    # Median decision time: the timed answers sorted by annotator, then by time taken.
    timed_order = np.lexsort((ms[timed], who[timed]))
    sorted_ms, sorted_who = ms[timed][timed_order], who[timed][timed_order]
    n_timed = np.bincount(sorted_who, minlength=n)
    first = np.r_[0, np.cumsum(n_timed)[:-1]]
    lo = np.minimum(first + (n_timed - 1) // 2, max(len(sorted_ms) - 1, 0))
    hi = np.minimum(first + n_timed // 2, max(len(sorted_ms) - 1, 0))
    median = (sorted_ms[lo] + sorted_ms[hi]) / 2 if len(sorted_ms) else np.full(n, np.nan)
    ends = np.r_[starts[1:], True]
    first_us, last_us = created[starts], created[ends]  # each annotator's answers are in time order
    columns = {
        "judgements": np.bincount(who, minlength=n),
        **{c: per(choice == code) for c, code in CHOICE_CODE.items()},
        "left": per((a & left_is_a) | (b & ~left_is_a)),
        "timed": per(timed),
        "too_fast": per(too_fast),
        "active_s": np.bincount(mine, weights=active, minlength=n),
    }
    counts = {key: values.astype(np.int64).tolist() for key, values in columns.items() if key != "active_s"}
    active_s, medians = columns["active_s"].tolist(), median.tolist()
    timed_any, firsts, lasts = (n_timed > 0).tolist(), first_us.tolist(), last_us.tolist()
    out = {}
    for i, uid in enumerate(annotator_ids.tolist()):
        figures = {key: values[i] for key, values in counts.items()}
        figures["median_ms"] = medians[i] if timed_any[i] else None
        figures["active_s"] = active_s[i]
        figures["first_at"] = as_datetime(firsts[i]).isoformat()
        figures["last_at"] = as_datetime(lasts[i]).isoformat()
        out[str(uid)] = figures
    return out


def parse_time(value: str | None) -> datetime | None:
    """An ISO timestamp from a snapshot, as an aware datetime."""
    if not value:
        return None
    parsed = datetime.fromisoformat(value)
    return parsed if timezone.is_aware(parsed) else timezone.make_aware(parsed)
