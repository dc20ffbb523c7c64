"""Domain model of annotation: projects, trajectories, segments and their rendered clips."""

import uuid

from django.conf import settings
from django.core.exceptions import ValidationError
from django.db import models
from django.db.models import Q

from annotation.sim.envs import SUPPORTED_ENVS


class AggregationMethod(models.TextChoices):
    """How a project's votes become preferences."""

    MAJORITY = "majority", "Majority vote"
    DAWID_SKENE = "dawid_skene", "Dawid-Skene (annotator confusion matrices)"


class Project(models.Model):
    """A labeling project: one environment, its instructions and its quality settings."""

    class Status(models.TextChoices):
        ACTIVE = "active", "Active"
        PAUSED = "paused", "Paused"
        ARCHIVED = "archived", "Archived"

    class Selection(models.TextChoices):
        RANDOM = "random", "Random pairs"
        ACTIVE = "active", "Active (ensemble disagreement)"

    name = models.CharField(max_length=200, unique=True)
    instructions = models.TextField(
        blank=True,
        help_text="Markdown shown to annotators before the qualification test and one click away while labeling.",
    )
    environment = models.CharField(
        max_length=64,
        choices=[(e, e) for e in SUPPORTED_ENVS],
        default="HalfCheetah-v5",
        help_text="Gymnasium MuJoCo environment the trajectories come from.",
    )
    mjcf_model = models.FileField(
        "MJCF model",
        upload_to="models/",
        blank=True,
        help_text="Optional self-contained MJCF file that replaces the environment's model in clips rendered after "
        "the upload: the same joints with other looks (colours, lights, floor). Checked when uploaded.",
    )
    segment_seconds = models.FloatField(default=1.5, help_text="Length of a segment in simulated seconds.")
    fps = models.PositiveSmallIntegerField(default=30, help_text="Frames per second of rendered clips.")
    render_width = models.PositiveSmallIntegerField(default=256)
    render_height = models.PositiveSmallIntegerField(default=256)
    votes_per_pair = models.PositiveSmallIntegerField(default=3)
    max_votes_per_pair = models.PositiveSmallIntegerField(
        default=5, help_text="Votes a split pair may collect before it is closed without a majority."
    )
    overlap_fraction = models.FloatField(default=0.15)
    overlap_votes = models.PositiveSmallIntegerField(default=5)
    qualification_size = models.PositiveSmallIntegerField(default=20)
    qualification_pass_mark = models.FloatField(default=0.9, help_text="Accuracy must be strictly above this.")
    qualification_cooldown_minutes = models.PositiveIntegerField(default=10)
    qualification_max_attempts = models.PositiveSmallIntegerField(default=3)
    honeypot_rate = models.FloatField(default=0.05)
    honeypot_min_accuracy = models.FloatField(default=0.8)
    honeypot_min_count = models.PositiveSmallIntegerField(
        default=5, help_text="Honeypots an annotator answers before their honeypot accuracy can pause them."
    )
    selection_strategy = models.CharField(max_length=16, choices=Selection.choices, default=Selection.RANDOM)
    random_phase_pairs = models.PositiveIntegerField(
        default=300, help_text="Pairs sampled at random before active selection takes over."
    )
    retrain_every = models.PositiveIntegerField(
        default=0, help_text="Retrain the reward model after this many new preferences (0: only when started by hand)."
    )
    lease_minutes = models.PositiveSmallIntegerField(default=5)
    alpha_target = models.FloatField(default=0.7)
    price_per_comparison = models.DecimalField(max_digits=8, decimal_places=4, default=0)
    aggregation_method = models.CharField(
        max_length=16,
        choices=AggregationMethod.choices,
        default=AggregationMethod.MAJORITY,
        help_text="Majority vote per pair, or Dawid-Skene over all complete pairs (refitted after new votes).",
    )
    status = models.CharField(max_length=16, choices=Status.choices, default=Status.ACTIVE)
    created_by = models.ForeignKey(
        settings.AUTH_USER_MODEL, null=True, blank=True, on_delete=models.SET_NULL, related_name="+"
    )
    created_at = models.DateTimeField(auto_now_add=True)

    class Meta:
        ordering = ["name"]
        constraints = [
            models.CheckConstraint(condition=Q(segment_seconds__gt=0), name="project_segment_seconds_positive"),
            models.CheckConstraint(condition=Q(fps__gte=1) & Q(fps__lte=120), name="project_fps_range"),
            models.CheckConstraint(condition=Q(votes_per_pair__gte=1), name="project_votes_positive"),
            models.CheckConstraint(
                condition=Q(max_votes_per_pair__gte=models.F("votes_per_pair")), name="project_max_votes_gte_votes"
            ),
            models.CheckConstraint(
                condition=Q(overlap_fraction__gte=0) & Q(overlap_fraction__lte=1), name="project_overlap_fraction_range"
            ),
            models.CheckConstraint(
                condition=Q(honeypot_rate__gte=0) & Q(honeypot_rate__lte=1), name="project_honeypot_range"
            ),
            models.CheckConstraint(
                condition=Q(render_width__gte=16)
                & Q(render_height__gte=16)
                & Q(render_width__lte=1920)
                & Q(render_height__lte=1920),
                name="project_render_size_range",
            ),
        ]

    def __str__(self) -> str:
        return self.name

    def clean(self) -> None:
        """Refuse an MJCF model the render workers could not use for this environment's states."""
        super().clean()
        if not self.mjcf_model or self.environment not in SUPPORTED_ENVS:
            return
        from annotation.rendering.mjcf import MAX_MJCF_BYTES, MjcfError, check_mjcf

        field = self.mjcf_model
        try:
            if field._committed:  # already stored: read it back from the storage
                with field.storage.open(field.name, "rb") as fh:
                    xml = fh.read(MAX_MJCF_BYTES + 1)
            else:  # a new upload, not saved yet; the storage rewinds it when it saves
                field.file.seek(0)
                xml = field.file.read(MAX_MJCF_BYTES + 1)
        except OSError as exc:
            raise ValidationError({"mjcf_model": f"The MJCF file cannot be read ({exc}); upload it again."}) from exc
        try:
            check_mjcf(xml, self.environment)
        except MjcfError as exc:
            raise ValidationError({"mjcf_model": str(exc)}) from exc


class Trajectory(models.Model):
    """One episode of a robot in the project's environment, with its arrays in one .npz file."""

    class Source(models.TextChoices):
        RANDOM = "random", "Uniform random policy"
        SCRIPTED = "scripted", "Scripted gait"
        POLICY = "policy", "Policy checkpoint"
        TELEOP = "teleop", "Teleoperation"
        UPLOAD = "upload", "Upload"

    project = models.ForeignKey(Project, on_delete=models.CASCADE, related_name="trajectories")
    source = models.CharField(max_length=16, choices=Source.choices)
    data = models.FileField(
        upload_to="trajectories/", help_text="qpos, qvel, observations, actions (+ rewards, successes)."
    )
    sha256 = models.CharField(max_length=64)
    length = models.PositiveIntegerField(help_text="Number of steps (actions).")
    obs_dim = models.PositiveIntegerField()
    act_dim = models.PositiveIntegerField()
    has_rewards = models.BooleanField(default=False)
    has_successes = models.BooleanField(default=False)
    true_return = models.FloatField(null=True, blank=True, help_text="Sum of the environment's rewards, when known.")
    policy_name = models.CharField(max_length=200, blank=True)
    training_step = models.BigIntegerField(null=True, blank=True)
    metadata = models.JSONField(default=dict, blank=True)
    created_by = models.ForeignKey(
        settings.AUTH_USER_MODEL, null=True, blank=True, on_delete=models.SET_NULL, related_name="+"
    )
    created_at = models.DateTimeField(auto_now_add=True)

    class Meta:
        ordering = ["id"]
        verbose_name_plural = "trajectories"
        constraints = [
            models.CheckConstraint(condition=Q(length__gte=1), name="trajectory_length_positive"),
            models.UniqueConstraint(fields=["project", "sha256"], name="trajectory_unique_content_per_project"),
        ]

    def __str__(self) -> str:
        return f"{self.project} / trajectory {self.pk} ({self.get_source_display()}, {self.length} steps)"


class Segment(models.Model):
    """A fixed-length window of a trajectory: the unit that is rendered and compared."""

    trajectory = models.ForeignKey(Trajectory, on_delete=models.CASCADE, related_name="segments")
    project = models.ForeignKey(Project, on_delete=models.CASCADE, related_name="segments")
    start = models.PositiveIntegerField()
    length = models.PositiveIntegerField()
    true_return = models.FloatField(
        null=True, blank=True, help_text="Sum of true rewards over the segment, when known."
    )
    success = models.BooleanField(
        null=True, blank=True, help_text="Whether any step of the segment succeeded, when known."
    )

    class Meta:
        ordering = ["trajectory_id", "start"]
        constraints = [
            models.CheckConstraint(condition=Q(length__gte=1), name="segment_length_positive"),
            models.UniqueConstraint(fields=["trajectory", "start", "length"], name="segment_unique_window"),
        ]

    def __str__(self) -> str:
        return f"segment {self.pk} (trajectory {self.trajectory_id}, steps {self.start}-{self.start + self.length})"


class Clip(models.Model):
    """The rendered media of a segment: browser video, poster image and a small frame array."""

    class Status(models.TextChoices):
        PENDING = "pending", "Pending"
        RENDERING = "rendering", "Rendering"
        READY = "ready", "Ready"
        FAILED = "failed", "Failed"

    segment = models.OneToOneField(Segment, on_delete=models.CASCADE, related_name="clip")
    token = models.UUIDField(default=uuid.uuid4, unique=True, editable=False, help_text="Opaque id used in media URLs.")
    status = models.CharField(max_length=16, choices=Status.choices, default=Status.PENDING, db_index=True)
    video = models.FileField(upload_to="clips/", blank=True)
    poster = models.FileField(upload_to="clips/", blank=True)
    frames = models.FileField(
        upload_to="clips/", blank=True, help_text="uint8 (N, 96, 96, 3) frames for vision models."
    )
    n_frames = models.PositiveIntegerField(null=True, blank=True)
    duration_s = models.FloatField(null=True, blank=True)
    width = models.PositiveSmallIntegerField(null=True, blank=True)
    height = models.PositiveSmallIntegerField(null=True, blank=True)
    fps = models.PositiveSmallIntegerField(null=True, blank=True)
    render_seconds = models.FloatField(null=True, blank=True)
    attempts = models.PositiveSmallIntegerField(default=0)
    error = models.TextField(blank=True)
    updated_at = models.DateTimeField(auto_now=True)

    class Meta:
        constraints = [
            models.CheckConstraint(
                condition=~Q(status="ready") | (~Q(video="") & ~Q(poster="") & ~Q(frames="")),
                name="clip_ready_has_media",
            ),
            models.CheckConstraint(condition=~Q(status="failed") | ~Q(error=""), name="clip_failed_has_error"),
        ]

    def __str__(self) -> str:
        return f"clip of {self.segment} ({self.status})"


class Membership(models.Model):
    """An annotator admitted to a project, with their standing there."""

    class Status(models.TextChoices):
        ACTIVE = "active", "Active"
        PAUSED = "paused", "Paused"
        REMOVED = "removed", "Removed"

    project = models.ForeignKey(Project, on_delete=models.CASCADE, related_name="memberships")
    user = models.ForeignKey(settings.AUTH_USER_MODEL, on_delete=models.CASCADE, related_name="memberships")
    status = models.CharField(max_length=16, choices=Status.choices, default=Status.ACTIVE)
    status_reason = models.CharField(max_length=300, blank=True)
    qualified_at = models.DateTimeField(
        null=True, blank=True, help_text="When the annotator passed the qualification test."
    )
    admitted_at = models.DateTimeField(auto_now_add=True)

    class Meta:
        constraints = [models.UniqueConstraint(fields=["project", "user"], name="membership_unique")]

    def __str__(self) -> str:
        return f"{self.user} in {self.project} ({self.status})"

    @property
    def may_work(self) -> bool:
        """Qualified and active: may be given production pairs."""
        return self.status == self.Status.ACTIVE and self.qualified_at is not None


class Invitation(models.Model):
    """A sign-up link for a project: for one person (max_uses 1) or for many (max_uses empty)."""

    project = models.ForeignKey(Project, on_delete=models.CASCADE, related_name="invitations")
    token = models.CharField(max_length=64, unique=True)
    email = models.EmailField(blank=True, help_text="Who it is for, if for one person.")
    max_uses = models.PositiveIntegerField(null=True, blank=True, help_text="Empty: unlimited (an open sign-up link).")
    uses = models.PositiveIntegerField(default=0)
    expires_at = models.DateTimeField(null=True, blank=True)
    created_by = models.ForeignKey(settings.AUTH_USER_MODEL, null=True, on_delete=models.SET_NULL, related_name="+")
    created_at = models.DateTimeField(auto_now_add=True)

    class Meta:
        constraints = [
            models.CheckConstraint(
                condition=Q(max_uses__isnull=True) | Q(uses__lte=models.F("max_uses")),
                name="invitation_uses_within_max",
            )
        ]

    def __str__(self) -> str:
        return f"invitation to {self.project}" + (f" for {self.email}" if self.email else " (open link)")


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
    expires_at = models.DateTimeField()

    class Meta:
        constraints = [models.UniqueConstraint(fields=["pair", "annotator"], name="assignment_once_per_annotator")]
        indexes = [models.Index(fields=["annotator", "state"], name="assignment_annotator_idx")]

    def __str__(self) -> str:
        return f"{self.annotator} on pair {self.pair_id} ({self.state})"


class Judgement(models.Model):
    """One annotator's answer on one pair, in segment terms, with how it was shown and how long it took."""

    pair = models.ForeignKey(Pair, on_delete=models.CASCADE, related_name="judgements")
    slot = models.OneToOneField(Slot, on_delete=models.PROTECT, related_name="judgement")
    annotator = models.ForeignKey(settings.AUTH_USER_MODEL, on_delete=models.CASCADE, related_name="judgements")
    assignment = models.OneToOneField(Assignment, on_delete=models.PROTECT, related_name="judgement")
    choice = models.CharField(max_length=16, choices=Choice.choices)
    left_is_a = models.BooleanField()
    decision_ms = models.PositiveIntegerField(null=True, blank=True)
    client_id = models.UUIDField(help_text="Client submission id: a repeated submit is a no-op.")
    late = models.BooleanField(default=False, help_text="Submitted after the lease expired, while a slot was free.")
    flagged = models.BooleanField(default=False, help_text="Flagged for review (quality checks); kept, not deleted.")
    created_at = models.DateTimeField(auto_now_add=True, db_index=True)

    class Meta:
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


class ApiToken(models.Model):
    """A REST API credential of a project manager or ML engineer; only its sha256 is stored."""

    class Scope(models.TextChoices):
        READ = "read", "Read (projects, segments, pairs, judgements, preferences, exports, runs, bundles)"
        WRITE = "write", "Write (upload trajectories, start and cancel training)"

    user = models.ForeignKey(settings.AUTH_USER_MODEL, on_delete=models.CASCADE, related_name="api_tokens")
    name = models.CharField(max_length=100, help_text="What the token is for, e.g. 'PPO cluster run 7'.")
    prefix = models.CharField(
        max_length=16, db_index=True, help_text="The first characters of the secret, for display."
    )
    key_hash = models.CharField(max_length=64, unique=True, help_text="sha256 (hex) of the secret.")
    can_read = models.BooleanField(default=True)
    can_write = models.BooleanField(default=False)
    created_at = models.DateTimeField(auto_now_add=True)
    last_used_at = models.DateTimeField(null=True, blank=True)
    expires_at = models.DateTimeField(null=True, blank=True)
    revoked_at = models.DateTimeField(null=True, blank=True)

    class Meta:
        ordering = ["-created_at"]
        verbose_name = "API token"
        constraints = [
            models.CheckConstraint(condition=Q(can_read=True) | Q(can_write=True), name="api_token_has_scope")
        ]

    def __str__(self) -> str:
        return f"{self.prefix}… ({self.name}, {self.user})"

    @property
    def scopes(self) -> list[str]:
        """The scopes granted, as strings."""
        return [s for s, granted in ((self.Scope.READ, self.can_read), (self.Scope.WRITE, self.can_write)) if granted]

    @property
    def is_revoked(self) -> bool:
        """Revoked tokens are refused."""
        return self.revoked_at is not None


class DatasetExport(models.Model):
    """A versioned, immutable snapshot of a project's preferences, built by a worker into one file."""

    class Format(models.TextChoices):
        JSONL = "jsonl", "JSONL + per-segment .npz, zipped"
        PARQUET = "parquet", "Parquet tables, zipped"

    class Status(models.TextChoices):
        PENDING = "pending", "Pending"
        RUNNING = "running", "Running"
        READY = "ready", "Ready"
        FAILED = "failed", "Failed"

    project = models.ForeignKey(Project, on_delete=models.CASCADE, related_name="dataset_exports")
    version = models.PositiveIntegerField(help_text="1, 2, 3 … per project.")
    format = models.CharField(max_length=16, choices=Format.choices, default=Format.JSONL)
    filters = models.JSONField(default=dict, help_text="The normalized filters the snapshot was taken with.")
    snapshot_at = models.DateTimeField(help_text="Only preferences created up to this instant are included.")
    status = models.CharField(max_length=16, choices=Status.choices, default=Status.PENDING)
    progress = models.FloatField(default=0.0)
    counts = models.JSONField(default=dict, blank=True)
    sha256 = models.CharField(max_length=64, blank=True)
    file = models.FileField(upload_to="exports/", blank=True)
    size_bytes = models.BigIntegerField(null=True, blank=True)
    error = models.TextField(blank=True)
    created_by = models.ForeignKey(
        settings.AUTH_USER_MODEL, null=True, blank=True, on_delete=models.SET_NULL, related_name="+"
    )
    created_at = models.DateTimeField(auto_now_add=True)
    started_at = models.DateTimeField(null=True, blank=True)
    finished_at = models.DateTimeField(null=True, blank=True)

    class Meta:
        ordering = ["project_id", "-version"]
        constraints = [
            models.UniqueConstraint(fields=["project", "version"], name="dataset_export_unique_version"),
            models.CheckConstraint(
                condition=Q(progress__gte=0) & Q(progress__lte=1), name="dataset_export_progress_range"
            ),
            models.CheckConstraint(
                condition=~Q(status="ready") | (~Q(file="") & ~Q(sha256="")), name="dataset_export_ready_has_file"
            ),
        ]

    def __str__(self) -> str:
        return f"{self.project} dataset v{self.version} ({self.status})"


class QualitySnapshot(models.Model):
    """A project's quality figures (agreement, annotator figures, throughput), computed together and reused.

    Refreshed by the default-queue task after new votes and read by the PM dashboard; it is
    current while ``judgement_count`` and ``last_judgement_id`` match the project's judgements.
    """

    project = models.OneToOneField(Project, on_delete=models.CASCADE, related_name="quality_snapshot")
    judgement_count = models.PositiveIntegerField()
    last_judgement_id = models.BigIntegerField(null=True, blank=True)
    data = models.JSONField(default=dict)
    compute_ms = models.PositiveIntegerField(default=0)
    computed_at = models.DateTimeField()

    def __str__(self) -> str:
        return f"quality of {self.project} at {self.judgement_count} judgements"
