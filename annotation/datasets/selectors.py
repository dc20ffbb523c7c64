"""Reads of preferences for datasets and runs: filtered rows, per-annotator quality, agreement."""

import hashlib
import hmac
from collections.abc import Iterable, Iterator
from datetime import datetime

from django.conf import settings
from django.db.models import Count, Exists, F, OuterRef, Q, QuerySet

from annotation import crowd
from annotation.core.errors import ClipwiseError
from annotation.datasets.filters import (
    _QUALITY_METRICS,
    _SYNTHETIC_ACCOUNTS,
    LABELLED_OUTCOMES,
    UNLABELLED_OUTCOMES,
    VOTER_KINDS,
    DatasetFilters,
    quality_metric_register,
)
from annotation.labeling.selectors import crowd_judgements
from annotation.models import Choice, Judgement, Pair, Preference, Project


def annotator_quality(
    *, project: Project, metric: str = "agreement", as_of: datetime | None = None
) -> dict[int, float]:
    """Each annotator's quality in the project by the named measure (see quality_metrics())."""
    if metric not in _QUALITY_METRICS:
        raise ClipwiseError(f"quality_metric: must be one of {', '.join(_QUALITY_METRICS)}.", field="quality_metric")
    return _QUALITY_METRICS[metric](project=project, as_of=as_of)


def agreement_with_outcome(*, project: Project, as_of: datetime | None = None) -> dict[int, float]:
    """The share of each annotator's votes that match their pair's outcome, in SQL.

    A can't-tell vote matches an incomparable outcome; pairs closed as split count for nobody.
    Only preferences created up to as_of count, so a snapshot's figures can be recomputed.
    """
    judgements = Judgement.objects.filter(
        pair__project=project, pair__preference__outcome__in=[*LABELLED_OUTCOMES, Preference.Outcome.INCOMPARABLE]
    )
    if as_of is not None:
        judgements = judgements.filter(pair__preference__created_at__lte=as_of)
    agrees = Q(choice=F("pair__preference__outcome")) | Q(
        choice=Choice.CANT_TELL, pair__preference__outcome=Preference.Outcome.INCOMPARABLE
    )
    rows = judgements.values("annotator_id").annotate(n=Count("id"), agree=Count("id", filter=agrees))
    return {row["annotator_id"]: row["agree"] / row["n"] for row in rows}


def agreement_with_others(*, project: Project, as_of: datetime | None = None) -> dict[int, float]:
    """The PM dashboard's figure: how often an annotator's A/B/equal answer equals the others' strict majority.

    Computed now by annotation.crowd over the complete production and overlap pairs (as_of is
    not applied: the dashboard has no history either); annotators never compared are left out.
    """
    pair_ids, annotator_ids, units, workers, labels = crowd_judgements(project=project)
    if len(pair_ids) == 0:
        return {}
    agreed, compared = crowd.loo_majority_agreement(
        units=units, workers=workers, labels=labels, n_units=len(pair_ids), n_workers=len(annotator_ids)
    )
    return {int(uid): float(a / c) for uid, a, c in zip(annotator_ids, agreed, compared, strict=True) if c > 0}


def builtin_quality_metrics_register() -> None:
    """Register annotation's own per-annotator quality metrics (at app start, see annotation.apps)."""
    quality_metric_register(name="agreement", fn=agreement_with_outcome)
    quality_metric_register(name="loo_agreement", fn=agreement_with_others)


def preferences_by_voters(preferences: QuerySet[Preference], *, voters: str) -> QuerySet[Preference]:
    """The preferences whose voters are all people ("human"), all synthetic ("synthetic"), or any ("all")."""
    if voters not in VOTER_KINDS:
        raise ValueError(f"voters must be one of {', '.join(VOTER_KINDS)}, not {voters!r}")
    if voters == "all":
        return preferences
    synthetic = _SYNTHETIC_ACCOUNTS[0]() if _SYNTHETIC_ACCOUNTS else []
    judgements = Judgement.objects.filter(pair_id=OuterRef("pair_id"))
    if voters == "human":
        return preferences.filter(~Exists(judgements.filter(annotator_id__in=synthetic)))
    return preferences.filter(
        Exists(judgements.filter(annotator_id__in=synthetic)) & ~Exists(judgements.exclude(annotator_id__in=synthetic))
    )


def preferences_filtered(
    *, project: Project, filters: DatasetFilters, as_of: datetime | None = None, quality: dict[int, float] | None = None
) -> QuerySet[Preference]:
    """The project's preferences that pass the filters, ordered by pair id (gold pairs never included).

    quality: the annotators' quality by filters.quality_metric, if the caller has it already.
    """
    qs = Preference.objects.filter(pair__project=project).exclude(pair__kind=Pair.Kind.GOLD)
    outcomes = list(LABELLED_OUTCOMES)
    if not filters.include_equal:
        outcomes.remove(Preference.Outcome.EQUAL)
    if filters.include_incomparable:
        outcomes += list(UNLABELLED_OUTCOMES)
    qs = qs.filter(outcome__in=outcomes)
    if filters.agreement == "unanimous":
        qs = qs.filter(agreement__gte=1.0)
    if as_of is not None:
        qs = qs.filter(created_at__lte=as_of)
    if filters.created_after is not None:
        qs = qs.filter(created_at__gte=filters.created_after)
    if filters.created_before is not None:
        qs = qs.filter(created_at__lt=filters.created_before)
    qs = preferences_by_voters(qs, voters=filters.voters)
    if filters.min_annotator_quality is not None:
        if quality is None:
            quality = annotator_quality(project=project, metric=filters.quality_metric, as_of=as_of)
        below = [uid for uid, q in quality.items() if q < filters.min_annotator_quality]
        voters = Judgement.objects.filter(pair_id=OuterRef("pair_id"))
        # Voters with no measured quality (only split pairs) do not pass a quality bar either.
        qs = qs.filter(
            ~Exists(voters.filter(annotator_id__in=below)) & ~Exists(voters.exclude(annotator_id__in=list(quality)))
        )
    return qs.order_by("pair_id")


def annotator_anon_id(*, project_id: int, user_id: int) -> str:
    """A stable per-project pseudonym of an annotator: a keyed hash, never the user id or name."""
    key = settings.CLIPWISE_ANONYMISATION_KEY.encode()
    digest = hmac.new(key, f"clipwise-annotator:{project_id}:{user_id}".encode(), hashlib.sha256).hexdigest()
    return f"ann_{digest[:16]}"


#: The columns preference_rows reads: plain values, no model instances (no reference cycles to wait for the GC).
PREFERENCE_FIELDS = (
    "pair_id",
    "pair__kind",
    "pair__segment_a_id",
    "pair__segment_b_id",
    "outcome",
    "mu_a",
    "votes_a",
    "votes_b",
    "votes_equal",
    "votes_cant_tell",
    "agreement",
    "method",
    "created_at",
)


def preference_values(preferences: QuerySet[Preference]) -> QuerySet:
    """The queryset as the dicts preference_rows reads."""
    return preferences.values(*PREFERENCE_FIELDS)


def preference_rows(*, preferences: Iterable[dict], project_id: int, batch_size: int = 2000) -> Iterator[dict]:
    """Dataset rows from preference_values dicts, in the order given, with their voters' pseudonyms.

    Voters are fetched one batch of pairs at a time, so memory is bounded by batch_size.
    """
    anon: dict[int, str] = {}
    batch: list[dict] = []

    def flush() -> Iterator[dict]:
        voters: dict[int, list[str]] = {}
        rows = (
            Judgement.objects.filter(pair_id__in=[p["pair_id"] for p in batch])
            .order_by("pair_id", "annotator_id")
            .values_list("pair_id", "annotator_id")
        )
        for pair_id, user_id in rows:
            if user_id not in anon:
                anon[user_id] = annotator_anon_id(project_id=project_id, user_id=user_id)
            voters.setdefault(pair_id, []).append(anon[user_id])
        for p in batch:
            mu_a = p["mu_a"]
            yield {
                "pair_id": p["pair_id"],
                "kind": p["pair__kind"],
                "segment_a": p["pair__segment_a_id"],
                "segment_b": p["pair__segment_b_id"],
                "outcome": p["outcome"],
                "mu": None if mu_a is None else [mu_a, 1.0 - mu_a],
                "votes": {
                    "a": p["votes_a"],
                    "b": p["votes_b"],
                    "equal": p["votes_equal"],
                    "cant_tell": p["votes_cant_tell"],
                },
                "agreement": p["agreement"],
                "annotators": sorted(voters.get(p["pair_id"], [])),
                "method": p["method"],
                "created_at": p["created_at"],
            }

    for preference in preferences:
        batch.append(preference)
        if len(batch) >= batch_size:
            yield from flush()
            batch = []
    if batch:
        yield from flush()
