"""ML API: pairs, the next queries, judgements and preferences."""

from drf_spectacular.utils import extend_schema
from rest_framework import serializers

from annotation.api.base import READ_ERRORS, MlListApi, _project
from annotation.core.http import error_responses
from annotation.datasets.filters import AGREEMENT_LEVELS, VOTER_KINDS, dataset_filters_from_query, quality_metrics
from annotation.datasets.selectors import annotator_anon_id, preference_rows, preference_values, preferences_filtered
from annotation.labeling.selectors import judgements_of, pairs_of, queries_next
from annotation.models import Choice, Judgement, Pair

# --- pairs, judgements, preferences ---------------------------------------------------


class VotesSerializer(serializers.Serializer):
    """Votes by answer, in segment terms."""

    a = serializers.IntegerField()
    b = serializers.IntegerField()
    equal = serializers.IntegerField()
    cant_tell = serializers.IntegerField()


class PreferenceSerializer(serializers.Serializer):
    """The aggregate of a complete pair: one line of a dataset."""

    pair_id = serializers.IntegerField()
    kind = serializers.CharField()
    segment_a = serializers.IntegerField()
    segment_b = serializers.IntegerField()
    outcome = serializers.CharField(help_text="a, b, equal, incomparable (can't-tell majority) or split.")
    mu = serializers.ListField(
        child=serializers.FloatField(),
        allow_null=True,
        help_text="[mu_a, mu_b]: [1,0], [0,1], [0.5,0.5]; null when unusable for training.",
    )
    votes = VotesSerializer()
    agreement = serializers.FloatField(help_text="Share of votes for the outcome (1.0 is unanimous).")
    annotators = serializers.ListField(child=serializers.CharField(), help_text="Per-project pseudonyms of the voters.")
    method = serializers.CharField()
    created_at = serializers.DateTimeField()


class PairSerializer(serializers.Serializer):
    """A pair to compare, its votes and (once complete) its preference."""

    id = serializers.IntegerField()
    kind = serializers.CharField()
    segment_a = serializers.IntegerField()
    segment_b = serializers.IntegerField()
    state = serializers.CharField()
    votes = serializers.IntegerField()
    required_votes = serializers.IntegerField()
    priority = serializers.FloatField()
    outcome = serializers.CharField(allow_null=True)
    mu = serializers.ListField(child=serializers.FloatField(), allow_null=True)
    agreement = serializers.FloatField(allow_null=True)
    created_at = serializers.DateTimeField()
    completed_at = serializers.DateTimeField(allow_null=True)


def _pair_data(pair: Pair) -> dict:
    preference = getattr(pair, "preference", None)
    mu = None if preference is None or preference.mu_a is None else [preference.mu_a, 1.0 - preference.mu_a]
    return {
        "id": pair.pk,
        "kind": pair.kind,
        "segment_a": pair.segment_a_id,
        "segment_b": pair.segment_b_id,
        "state": pair.state,
        "votes": pair.votes,
        "required_votes": pair.required_votes,
        "priority": pair.priority,
        "outcome": preference.outcome if preference else None,
        "mu": mu,
        "agreement": preference.agreement if preference else None,
        "created_at": pair.created_at,
        "completed_at": pair.completed_at,
    }


class PairListApi(MlListApi):
    """A project's pairs, gold pairs excepted (PM or ML engineer; read scope)."""

    class FilterSerializer(serializers.Serializer):
        state = serializers.ChoiceField(choices=Pair.State.choices, required=False)
        kind = serializers.ChoiceField(choices=[c for c in Pair.Kind.choices if c[0] != Pair.Kind.GOLD], required=False)

    @extend_schema(
        parameters=[FilterSerializer],
        responses={200: PairSerializer(many=True), **error_responses(400, *READ_ERRORS)},
        tags=["labels"],
    )
    def get(self, request, project_id: int):
        project = _project(request, project_id)
        f = self.FilterSerializer(data=request.query_params.dict())
        f.is_valid(raise_exception=True)
        qs = pairs_of(project=project, state=f.validated_data.get("state"), kind=f.validated_data.get("kind"))
        return self.paginate(qs, lambda rows: PairSerializer([_pair_data(p) for p in rows], many=True).data)


class QueryNextApi(MlListApi):
    """The next batch of queries annotators will be served, highest active-selection priority first (read scope)."""

    @extend_schema(responses={200: PairSerializer(many=True), **error_responses(*READ_ERRORS)}, tags=["labels"])
    def get(self, request, project_id: int):
        project = _project(request, project_id)
        return self.paginate(
            queries_next(project=project), lambda rows: PairSerializer([_pair_data(p) for p in rows], many=True).data
        )


class JudgementListApi(MlListApi):
    """A project's individual votes, annotators pseudonymised per project (PM or ML engineer; read scope)."""

    class FilterSerializer(serializers.Serializer):
        pair = serializers.IntegerField(required=False, min_value=1)
        created_after = serializers.DateTimeField(required=False, help_text="Only votes cast after this instant.")

    class OutputSerializer(serializers.Serializer):
        id = serializers.IntegerField()
        pair = serializers.IntegerField()
        annotator = serializers.CharField(help_text="A stable per-project pseudonym, never the user id or name.")
        choice = serializers.ChoiceField(choices=Choice.choices, help_text="In segment terms.")
        left_is_a = serializers.BooleanField(help_text="Screen order: segment A was shown on the left.")
        decision_ms = serializers.IntegerField(allow_null=True)
        late = serializers.BooleanField()
        created_at = serializers.DateTimeField()

    @extend_schema(
        parameters=[FilterSerializer],
        responses={200: OutputSerializer(many=True), **error_responses(400, *READ_ERRORS)},
        tags=["labels"],
    )
    def get(self, request, project_id: int):
        project = _project(request, project_id)
        f = self.FilterSerializer(data=request.query_params.dict())
        f.is_valid(raise_exception=True)
        qs = judgements_of(
            project=project, pair_id=f.validated_data.get("pair"), created_after=f.validated_data.get("created_after")
        )

        def to_data(rows: list[Judgement]) -> list:
            return self.OutputSerializer(
                [
                    {
                        "id": j.pk,
                        "pair": j.pair_id,
                        "annotator": annotator_anon_id(project_id=project.pk, user_id=j.annotator_id),
                        "choice": j.choice,
                        "left_is_a": j.left_is_a,
                        "decision_ms": j.decision_ms,
                        "late": j.late,
                        "created_at": j.created_at,
                    }
                    for j in rows
                ],
                many=True,
            ).data

        return self.paginate(qs, to_data)


def _one_of(choices) -> str:
    """A ChoiceField's refusal that names the choices."""
    return '"{input}" is not a valid choice; use one of ' + ", ".join(choices) + "."


class DatasetFilterSerializer(serializers.Serializer):
    """Which preferences a dataset holds (the same filters for the list and for exports)."""

    # It describes the filters in the schema; the values are checked by the one validator,
    # annotation.datasets.filters.dataset_filters_parse, so its messages and rules are the API's.

    agreement = serializers.ChoiceField(
        choices=AGREEMENT_LEVELS,
        default="majority",
        error_messages={"invalid_choice": _one_of(AGREEMENT_LEVELS)},
        help_text="majority: every plurality outcome; unanimous: only pairs where every vote agreed.",
    )
    include_equal = serializers.BooleanField(default=True, help_text="Keep 'about equal' outcomes (mu [0.5, 0.5]).")
    include_incomparable = serializers.BooleanField(
        default=False, help_text="Keep can't-tell majorities and splits (mu null): for analysis, never for training."
    )
    min_annotator_quality = serializers.FloatField(
        required=False,
        allow_null=True,
        min_value=0,
        max_value=1,
        help_text="Keep only pairs whose every voter's quality is at least this.",
    )
    quality_metric = serializers.ChoiceField(
        choices=quality_metrics(),
        default="agreement",
        error_messages={"invalid_choice": _one_of(quality_metrics())},
        help_text="agreement: share of the annotator's votes matching the pair's outcome (as of the snapshot); "
        "loo_agreement: the dashboard's agreement with the other voters' majority; honeypot: honeypot accuracy.",
    )
    voters = serializers.ChoiceField(
        choices=VOTER_KINDS,
        default="all",
        error_messages={"invalid_choice": _one_of(VOTER_KINDS)},
        help_text="all: every pair; human: only pairs no synthetic annotator voted on; "
        "synthetic: only pairs labelled by synthetic annotators alone.",
    )
    created_after = serializers.DateTimeField(
        required=False, allow_null=True, help_text="Preferences aggregated at or after this."
    )
    created_before = serializers.DateTimeField(
        required=False, allow_null=True, help_text="Preferences aggregated before this."
    )


class PreferenceListApi(MlListApi):
    """A project's preferences, filtered as an export would be (PM or ML engineer; read scope)."""

    @extend_schema(
        parameters=[DatasetFilterSerializer],
        responses={200: PreferenceSerializer(many=True), **error_responses(400, *READ_ERRORS)},
        tags=["labels"],
    )
    def get(self, request, project_id: int):
        project = _project(request, project_id)
        # DatasetFilterSerializer documents the parameters; dataset_filters_from_query checks them.
        filters = dataset_filters_from_query(request.query_params.dict())
        qs = preference_values(preferences_filtered(project=project, filters=filters))
        return self.paginate(
            qs,
            lambda rows: (
                PreferenceSerializer(list(preference_rows(preferences=rows, project_id=project.pk)), many=True).data
            ),
        )
