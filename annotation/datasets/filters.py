"""Which preferences a dataset (or a training run) uses: the one filter validator and its registries."""

from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from datetime import UTC, datetime

from django.db.models import QuerySet
from django.utils import timezone
from django.utils.dateparse import parse_datetime

from annotation.core.errors import ClipwiseError
from annotation.models import Preference

#: Outcomes with a training label (mu); the others (incomparable, split) are analysis-only.
LABELLED_OUTCOMES = (Preference.Outcome.A, Preference.Outcome.B, Preference.Outcome.EQUAL)
#: Outcomes without one: a can't-tell majority, or no majority at the vote limit.
UNLABELLED_OUTCOMES = (Preference.Outcome.INCOMPARABLE, Preference.Outcome.SPLIT)
AGREEMENT_LEVELS = ("majority", "unanimous")
#: Whose votes a dataset keeps: every pair, pairs only people voted on, pairs only synthetic annotators voted on.
VOTER_KINDS = ("all", "human", "synthetic")
#: An annotator quality measure: (project=, as_of=) -> {user id: quality in 0..1}.
QualityFn = Callable[..., dict[int, float]]
_QUALITY_METRICS: dict[str, QualityFn] = {}


def quality_metric_register(*, name: str, fn: QualityFn) -> None:
    """Offer another annotator quality measure to the min_annotator_quality filter (qualification adds "honeypot")."""
    _QUALITY_METRICS[name] = fn


#: () -> a queryset of the user ids of synthetic annotator accounts (reward_models registers its own).
_SYNTHETIC_ACCOUNTS: list[Callable[[], QuerySet]] = []


def synthetic_accounts_register(*, fn: Callable[[], QuerySet]) -> None:
    """Tell the voters filter which accounts are synthetic annotators; the last registration wins."""
    _SYNTHETIC_ACCOUNTS[:] = [fn]


def quality_metrics() -> tuple[str, ...]:
    """The names of the quality measures a filter can use."""
    return tuple(_QUALITY_METRICS)


@dataclass(frozen=True)
class DatasetFilters:
    """Which preferences of a project a dataset (export or list) holds."""

    agreement: str = "majority"
    """"majority": every pair with a plurality outcome; "unanimous": only pairs where every vote agreed."""
    include_equal: bool = True
    """Keep "about equal" outcomes (mu 0.5, 0.5)."""
    include_incomparable: bool = False
    """Keep can't-tell majorities and splits (mu null): for analysis only, never for training."""
    min_annotator_quality: float | None = None
    """Keep only pairs whose every voter has quality >= this (0..1); None keeps all."""
    quality_metric: str = "agreement"
    """"agreement": share of the annotator's votes matching the outcome (SQL, as of the snapshot);
    "loo_agreement": the dashboard's agreement with the other voters' majority; "honeypot": honeypot accuracy."""
    voters: str = "all"
    """"all": every pair; "human": only pairs no synthetic annotator voted on; "synthetic": only pairs
    labelled by synthetic annotators alone. A pair with both kinds of voter is in "all" only."""
    created_after: datetime | None = None
    """Keep preferences aggregated at or after this instant."""
    created_before: datetime | None = None
    """Keep preferences aggregated before this instant."""

    def to_json(self) -> dict:
        """The filters as JSON-ready values (datetimes as ISO 8601)."""
        out = asdict(self)
        for key in ("created_after", "created_before"):
            if out[key] is not None:
                out[key] = out[key].isoformat()
        return out


def dataset_filters_parse(*, data: dict | None) -> DatasetFilters:
    """Check filters given as JSON-like values and return them; unknown keys and bad values are refused.

    Raises:
        ClipwiseError: naming the filter at fault.
    """
    data = dict(data or {})
    known = set(DatasetFilters.__dataclass_fields__)
    unknown = sorted(set(data) - known)
    if unknown:
        raise ClipwiseError(
            f"{unknown[0]}: unknown filter; the filters are {', '.join(sorted(known))}.", field=unknown[0]
        )
    values: dict = {}
    agreement = data.get("agreement", "majority")
    if not isinstance(agreement, str) or agreement not in AGREEMENT_LEVELS:
        raise ClipwiseError(
            f"agreement: must be one of {', '.join(AGREEMENT_LEVELS)}, not {agreement!r}.", field="agreement"
        )
    values["agreement"] = agreement
    voters = data.get("voters", "all")
    if not isinstance(voters, str) or voters not in VOTER_KINDS:
        raise ClipwiseError(f"voters: must be one of {', '.join(VOTER_KINDS)}, not {voters!r}.", field="voters")
    values["voters"] = voters
    for key in ("include_equal", "include_incomparable"):
        if key in data:
            if not isinstance(data[key], bool):
                raise ClipwiseError(f"{key}: must be true or false.", field=key)
            values[key] = data[key]
    quality = data.get("min_annotator_quality")
    if quality is not None:
        if isinstance(quality, bool) or not isinstance(quality, (int, float)) or not 0 <= quality <= 1:
            raise ClipwiseError("min_annotator_quality: must be a number from 0 to 1.", field="min_annotator_quality")
        values["min_annotator_quality"] = float(quality)
    metric = data.get("quality_metric", "agreement")
    if not isinstance(metric, str) or metric not in _QUALITY_METRICS:
        raise ClipwiseError(f"quality_metric: must be one of {', '.join(_QUALITY_METRICS)}.", field="quality_metric")
    values["quality_metric"] = metric
    for key in ("created_after", "created_before"):
        raw = data.get(key)
        if raw is None:
            continue
        try:
            when = raw if isinstance(raw, datetime) else (parse_datetime(raw) if isinstance(raw, str) else None)
        except ValueError:  # well formed but not a date, e.g. month 13
            when = None
        if when is None:
            raise ClipwiseError(f"{key}: must be an ISO 8601 date and time, e.g. 2026-12-01T00:00:00Z.", field=key)
        if timezone.is_naive(when):
            when = timezone.make_aware(when, UTC)
        values[key] = when
    filters = DatasetFilters(**values)
    if filters.created_after and filters.created_before and filters.created_after >= filters.created_before:
        raise ClipwiseError("created_before: must be later than created_after.", field="created_before")
    return filters


#: Query-string spellings of true and false (as DRF's BooleanField reads them).
_TRUE, _FALSE = {"true", "1", "yes", "on"}, {"false", "0", "no", "off"}


def dataset_filters_from_query(params: Mapping[str, str]) -> DatasetFilters:
    """The filters of a query string (every value a string): typed, then checked by dataset_filters_parse.

    Parameters that are not filters (limit, offset) are left to the caller.

    Raises:
        ClipwiseError: naming the filter at fault.
    """
    data: dict = {}
    known = DatasetFilters.__dataclass_fields__
    for key, raw in params.items():
        if raw == "" or key not in known:
            continue
        if key in ("include_equal", "include_incomparable"):
            lowered = raw.strip().lower()
            data[key] = True if lowered in _TRUE else False if lowered in _FALSE else raw
        elif key == "min_annotator_quality":
            try:
                data[key] = float(raw)
            except ValueError:
                raise ClipwiseError(f"{key}: must be a number from 0 to 1.", field=key) from None
        else:
            data[key] = raw
    return dataset_filters_parse(data=data)
