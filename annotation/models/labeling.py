"""Labeling: Pair, its Slots (one per required vote), Assignment (a lease), Judgement (a vote), its void, Preference.

Judgements are append-only: a saved one is never changed (but for its review flag) or deleted, by the
ORM (JudgementQuerySet, Judgement.save/delete) or by SQL (the triggers of migration 0012). A wrong vote
is corrected by a JudgementVoid beside it (annotation.labeling.voiding), which aggregation honours.
"""

import uuid

from django.conf import settings
from django.core.exceptions import FieldError
from django.db import models
from django.db.models import Q

from annotation.models.media import Segment
from annotation.models.projects import Project


class Choice(models.TextChoices):
    """An answer in segment terms."""

    A = "a", "A better"
    B = "b", "B better"
    EQUAL = "equal", "About equal"
    CANT_TELL = "cant_tell", "Can't tell"


class Pair(models.Model):
    """Two segments to compare. Votes are held in slots, one per required vote."""

    class Kind(models.TextChoices):
        PRODUCTION = "production", "Production"
        OVERLAP = "overlap", "Overlap (agreement set)"
        GOLD = "gold", "Gold (qualification)"
        HONEYPOT = "honeypot", "Honeypot"

    class State(models.TextChoices):
        OPEN = "open", "Open"
        COMPLETE = "complete", "Complete"

    project = models.ForeignKey(Project, on_delete=models.CASCADE, related_name="pairs")
    segment_a = models.ForeignKey(Segment, on_delete=models.CASCADE, related_name="+")
    segment_b = models.ForeignKey(Segment, on_delete=models.CASCADE, related_name="+")
    kind = models.CharField(max_length=16, choices=Kind.choices, default=Kind.PRODUCTION)
    required_votes = models.PositiveSmallIntegerField()
    votes = models.PositiveSmallIntegerField(default=0, help_text="Judgements received.")
    priority = models.FloatField(default=0.0, help_text="Higher is served first (active selection).")
    state = models.CharField(max_length=16, choices=State.choices, default=State.OPEN)
    #: Serving order, kept by the database: overlap pairs first (0), then pairs closest to their votes.
    #: Honeypots are not in this order: each annotator meets them on their own schedule (leasing).
    kind_rank = models.GeneratedField(
        expression=models.Case(models.When(kind="overlap", then=0), default=1),
        output_field=models.SmallIntegerField(),
        db_persist=True,
    )
    remaining = models.GeneratedField(
        expression=models.F("required_votes") - models.F("votes"),
        output_field=models.SmallIntegerField(),
        db_persist=True,
    )
    created_at = models.DateTimeField(auto_now_add=True)
    completed_at = models.DateTimeField(null=True, blank=True)

    class Meta:
        constraints = [
            models.CheckConstraint(condition=~Q(segment_a=models.F("segment_b")), name="pair_distinct_segments"),
            models.CheckConstraint(
                condition=Q(votes__lte=models.F("required_votes")), name="pair_votes_within_required"
            ),
            # Honeypots repeat their gold pair's segments, once per batch they are mixed into.
            models.UniqueConstraint(
                fields=["project", "segment_a", "segment_b", "kind"],
                condition=~Q(kind="honeypot"),
                name="pair_unique_segments",
            ),
        ]
        indexes = [
            # The lease walks this index in order and stops at the first pair with a free slot.
            models.Index(
                fields=["project", "state", "-priority", "kind_rank", "remaining", "id"], name="pair_serving_idx"
            ),
            # The lease's honeypot branch (an annotator due a honeypot): the open honeypots in serving order.
            models.Index(
                fields=["project", "-priority", "remaining", "id"],
                condition=Q(state="open", kind="honeypot"),
                name="pair_honeypot_serving_idx",
            ),
            # The wide lease's random stretch of open work pairs in id order (sql.SAMPLE_ROWS, sql.START),
            # read by an index-only scan: it carries what the lease reads of each candidate.
            models.Index(
                fields=["project", "id"],
                include=["priority", "kind_rank", "remaining", "segment_a", "segment_b"],
                condition=Q(state="open", kind__in=["production", "overlap"]),
                name="pair_open_work_idx",
            ),
            # The beat sweep's "open with all its votes" pairs: a vote whose follow-up is pending
            # (a split, a honeypot, a race) or died. Nearly always empty, so the sweep reads nothing.
            models.Index(
                fields=["id"],
                condition=Q(state="open", votes__gte=models.F("required_votes")),
                name="pair_follow_up_due_idx",
            ),
        ]

    def __str__(self) -> str:
        return f"pair {self.pk} ({self.kind}, {self.votes}/{self.required_votes})"

    def get_additional_data(self) -> dict:
        """The project, so its History page finds this row's audit entries (django-auditlog stores it)."""
        return {"project_id": self.project_id}


class Slot(models.Model):
    """One vote of a pair. A slot is held by at most one live lease or one judgement.

    The slots of a pair are numbered 0..required_votes-1 and exist only up to that
    number, so the database itself bounds the votes a pair can collect.
    """

    pair = models.ForeignKey(Pair, on_delete=models.CASCADE, related_name="slots")
    number = models.PositiveSmallIntegerField()
    holder = models.OneToOneField(
        "Assignment", null=True, blank=True, on_delete=models.SET_NULL, related_name="held_slot"
    )
    lease_expires_at = models.DateTimeField(null=True, blank=True)
    filled = models.BooleanField(default=False)

    class Meta:
        constraints = [
            models.UniqueConstraint(fields=["pair", "number"], name="slot_unique_number"),
            models.CheckConstraint(
                condition=Q(holder__isnull=True) | Q(lease_expires_at__isnull=False), name="slot_lease_has_expiry"
            ),
        ]

    def __str__(self) -> str:
        return f"slot {self.number} of pair {self.pair_id}"


class Assignment(models.Model):
    """A pair shown to an annotator: the lease on a slot, and the screen order it was shown in."""

    class State(models.TextChoices):
        LIVE = "live", "Live"
        SUBMITTED = "submitted", "Submitted"
        EXPIRED = "expired", "Expired"

    pair = models.ForeignKey(Pair, on_delete=models.CASCADE, related_name="assignments")
    annotator = models.ForeignKey(settings.AUTH_USER_MODEL, on_delete=models.CASCADE, related_name="assignments")
    token = models.UUIDField(default=uuid.uuid4, unique=True, editable=False)
    left_is_a = models.BooleanField(help_text="Screen order: segment A was on the left.")
    state = models.CharField(max_length=16, choices=State.choices, default=State.LIVE)
    leased_at = models.DateTimeField()
    watch_from = models.DateTimeField(
        null=True,
        blank=True,
        help_text="When the pair could start playing, if later than the lease: a pair fetched ahead waits until "
        "the annotator's pair on screen could have played through. Watching is measured from here.",
    )
    expires_at = models.DateTimeField()

    class Meta:
        constraints = [models.UniqueConstraint(fields=["pair", "annotator"], name="assignment_once_per_annotator")]
        indexes = [models.Index(fields=["annotator", "state"], name="assignment_annotator_idx")]

    def __str__(self) -> str:
        return f"{self.annotator} on pair {self.pair_id} ({self.state})"


#: The one column of a saved judgement that may change: the review flag (quality checks set it, a PM clears it).
JUDGEMENT_MUTABLE_FIELDS = frozenset({"flagged"})


class AppendOnlyError(FieldError):
    """A saved judgement or void was about to be changed or deleted: history is not rewritten."""


class JudgementQuerySet(models.QuerySet):
    """Judgements: updates may set only the review flag, and nothing deletes them."""

    def update(self, **kwargs):
        if not set(kwargs) <= JUDGEMENT_MUTABLE_FIELDS:
            raise AppendOnlyError(
                "Judgements are append-only: only their review flag may change. Void a wrong one instead."
            )
        return super().update(**kwargs)

    def delete(self):
        raise AppendOnlyError("Judgements are never deleted. Void a wrong one instead (with a reason).")

    delete.queryset_only = True


class CountedJudgementManager(models.Manager.from_queryset(JudgementQuerySet)):
    """The votes that count: every judgement that has not been voided."""

    def get_queryset(self):
        return super().get_queryset().filter(void__isnull=True)


class Judgement(models.Model):
    """One annotator's answer on one pair, in segment terms, with how it was shown and how long it took.

    Append-only. ``Judgement.objects`` holds the judgements that count (not voided): every
    ORM read (aggregation, quality figures, exports, the ML API, training data) leaves voided
    ones out without saying so. ``Judgement.with_voided`` holds all of them (the admin, history).
    """

    pair = models.ForeignKey(Pair, on_delete=models.PROTECT, related_name="judgements")
    slot = models.OneToOneField(Slot, on_delete=models.PROTECT, related_name="judgement")
    annotator = models.ForeignKey(settings.AUTH_USER_MODEL, on_delete=models.PROTECT, related_name="judgements")
    assignment = models.OneToOneField(Assignment, on_delete=models.PROTECT, related_name="judgement")
    choice = models.CharField(max_length=16, choices=Choice.choices)
    left_is_a = models.BooleanField()
    decision_ms = models.PositiveIntegerField(null=True, blank=True)
    client_id = models.UUIDField(help_text="Client submission id: a repeated submit is a no-op.")
    late = models.BooleanField(default=False, help_text="Submitted after the lease expired, while a slot was free.")
    flagged = models.BooleanField(default=False, help_text="Flagged for review (quality checks); kept, not deleted.")
    created_at = models.DateTimeField(auto_now_add=True, db_index=True)

    objects = CountedJudgementManager()
    with_voided = models.Manager.from_queryset(JudgementQuerySet)()

    class Meta:
        base_manager_name = "with_voided"
        constraints = [
            models.UniqueConstraint(fields=["pair", "annotator"], name="judgement_once_per_annotator"),
            models.UniqueConstraint(fields=["annotator", "client_id"], name="judgement_client_id_once"),
        ]
        indexes = [
            # The few judgements waiting for review, found without reading the others.
            models.Index(fields=["annotator"], condition=Q(flagged=True), name="judgement_flagged_idx"),
        ]

    def __str__(self) -> str:
        return f"{self.annotator} on pair {self.pair_id}: {self.choice}"

    def save(self, *args, **kwargs):
        """Insert a new judgement; a saved one may only have its review flag saved (update_fields=["flagged"])."""
        fields = kwargs.get("update_fields")
        if not self._state.adding and not (fields and set(fields) <= JUDGEMENT_MUTABLE_FIELDS):
            raise AppendOnlyError("Judgements are append-only: only their review flag may change (update_fields).")
        super().save(*args, **kwargs)

    def delete(self, *args, **kwargs):
        raise AppendOnlyError("Judgements are never deleted. Void a wrong one instead (with a reason).")

    @property
    def voided(self) -> bool:
        """Whether a PM voided this judgement (it no longer counts)."""
        return JudgementVoid.objects.filter(judgement_id=self.pk).exists()


class JudgementVoid(models.Model):
    """A correction: this judgement no longer counts, with why, who said so and when. Append-only too.

    Made by annotation.labeling.voiding.judgement_void, which takes the vote off its pair and
    reopens it for a replacement vote. One per judgement (a second void is refused).
    """

    judgement = models.OneToOneField(Judgement, on_delete=models.PROTECT, related_name="void")
    reason = models.TextField(help_text="Why this vote no longer counts; kept with it for good.")
    author = models.ForeignKey(settings.AUTH_USER_MODEL, on_delete=models.PROTECT, related_name="+")
    created_at = models.DateTimeField(auto_now_add=True)

    class Meta:
        constraints = [models.CheckConstraint(condition=~Q(reason=""), name="judgement_void_has_reason")]

    def __str__(self) -> str:
        return f"void of judgement {self.judgement_id}"

    def save(self, *args, **kwargs):
        if not self._state.adding:
            raise AppendOnlyError("A void is never changed.")
        super().save(*args, **kwargs)

    def delete(self, *args, **kwargs):
        raise AppendOnlyError("A void is never deleted: a voided vote stays voided.")

    def get_additional_data(self) -> dict:
        """The project, for the audit log's per-project history (django-auditlog calls this)."""
        pair_id = Judgement.with_voided.filter(pk=self.judgement_id).values_list("pair_id", flat=True).first()
        return {"project_id": Pair.objects.filter(pk=pair_id).values_list("project_id", flat=True).first()}


class Preference(models.Model):
    """The aggregate of a complete pair: mu over (A, B) as in Christiano et al. 2017."""

    class Outcome(models.TextChoices):
        A = "a", "A better"
        B = "b", "B better"
        EQUAL = "equal", "About equal"
        INCOMPARABLE = "incomparable", "Incomparable (can't-tell majority)"
        SPLIT = "split", "No majority at the vote limit"

    class Method(models.TextChoices):
        MAJORITY = "majority", "Majority vote"
        DAWID_SKENE = "dawid_skene", "Dawid-Skene"

    pair = models.OneToOneField(Pair, on_delete=models.CASCADE, related_name="preference")
    outcome = models.CharField(max_length=16, choices=Outcome.choices)
    mu_a = models.FloatField(
        null=True, blank=True, help_text="mu for A: 1, 0 or 0.5; empty when not usable for training."
    )
    votes_a = models.PositiveSmallIntegerField(default=0)
    votes_b = models.PositiveSmallIntegerField(default=0)
    votes_equal = models.PositiveSmallIntegerField(default=0)
    votes_cant_tell = models.PositiveSmallIntegerField(default=0)
    agreement = models.FloatField(help_text="Share of votes for the outcome (1.0 is unanimous).")
    method = models.CharField(max_length=16, choices=Method.choices, default=Method.MAJORITY)
    created_at = models.DateTimeField(auto_now_add=True)

    class Meta:
        constraints = [
            models.CheckConstraint(
                condition=(Q(outcome="a", mu_a=1.0) | Q(outcome="b", mu_a=0.0) | Q(outcome="equal", mu_a=0.5)
                           | Q(outcome__in=["incomparable", "split"], mu_a__isnull=True)),
                name="preference_mu_matches_outcome",
            )
        ]  # fmt: skip

    def __str__(self) -> str:
        return f"pair {self.pair_id}: {self.outcome} ({self.agreement:.0%})"

    @property
    def n_votes(self) -> int:
        """All votes cast, can't tell included."""
        return self.votes_a + self.votes_b + self.votes_equal + self.votes_cant_tell

    @property
    def unanimous(self) -> bool:
        """Every vote went to the outcome."""
        return self.agreement >= 1.0
