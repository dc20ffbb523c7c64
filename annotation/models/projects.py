"""Projects and the people on them: Project, its aggregation method, Membership, Invitation."""

import uuid

from django.conf import settings
from django.core.exceptions import ValidationError
from django.db import models
from django.db.models import Q

from annotation.rendering.mjcf import MAX_MJCF_BYTES, MjcfError, check_mjcf
from annotation.sim.envs import SUPPORTED_ENVS


def mjcf_upload_to(instance, filename: str) -> str:
    """Where an uploaded MJCF model is stored: a generated name with the .xml extension, never the upload's name.

    An upload named colours2.html must not be kept (and served) as HTML from the site's origin.
    """
    return f"models/{uuid.uuid4().hex}.xml"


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
    criterion = models.CharField(
        max_length=200,
        blank=True,
        help_text="One line saying what “better” means, shown above the clips (for example "
        "“runs forward faster and more smoothly”).",
    )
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
        upload_to=mjcf_upload_to,
        blank=True,
        help_text="Optional self-contained MJCF file that replaces the environment's model in clips rendered after "
        "the upload: the same joints with other looks (colours, lights, floor). Checked when uploaded.",
    )
    segment_seconds = models.FloatField(default=1.5, help_text="Length of a segment in simulated seconds.")
    fps = models.PositiveSmallIntegerField(default=30, help_text="Frames per second of rendered clips.")
    render_width = models.PositiveSmallIntegerField(
        default=384,
        help_text="Width in pixels of rendered clips. The label page shows each clip about 420 pixels wide on a "
        "1366x768 screen (up to 620 on larger ones); 384 looks sharp there (bench/RESULTS.md#render_size).",
    )
    render_height = models.PositiveSmallIntegerField(default=384, help_text="Height in pixels of rendered clips.")
    # Quotas (annotation.media.quotas): what one upload and the whole project may ask of storage and renders.
    max_upload_mib = models.PositiveIntegerField(
        "largest upload (MiB)",
        default=50,
        help_text="Largest trajectory file one upload may send, in MiB (the site's CLIPWISE_UPLOAD_MAX_BYTES caps it).",
    )
    max_segments_per_upload = models.PositiveIntegerField(
        "segments per upload",
        default=200,
        help_text="Most segments (and clips to render) one trajectory may make; a longer one is refused.",
    )
    max_segments = models.PositiveIntegerField(
        "segments in the project",
        default=20_000,
        help_text="Most segments the project may hold; an upload or rollout that would go over is refused.",
    )
    max_render_frames_queued = models.PositiveIntegerField(
        "video frames queued for rendering",
        default=36_000,
        help_text="Most video frames the project's clips waiting for a render worker may add up to (36,000 frames "
        "are 800 clips of 1.5 s at 30 fps); new work is refused until the queue drains.",
    )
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
    max_live_leases = models.PositiveSmallIntegerField(
        default=2,
        help_text="Unanswered pairs one annotator may hold at a time: the pair on screen and one fetched ahead. "
        "Asking for more is refused until they answer or leave one.",
    )
    require_watching = models.BooleanField(
        default=True,
        help_text="Refuse an answer that comes before both clips could have played through once "
        "(measured from the lease). Synthetic annotators are exempt.",
    )
    min_decision_ms = models.PositiveIntegerField(
        default=1000,
        help_text="An answer reported faster than this many milliseconds counts as too fast (as does one that "
        "arrives before the clips could have played through).",
    )
    too_fast_window = models.PositiveSmallIntegerField(
        default=20,
        help_text="Recent answers the speed check looks at; it judges once an annotator has this many "
        "(0 turns the check off).",
    )
    too_fast_share = models.FloatField(
        default=0.5,
        help_text="Pause an annotator (and flag those answers for review) when more than this share of "
        "their recent answers is too fast.",
    )
    alpha_target = models.FloatField(default=0.7)
    price_per_comparison = models.DecimalField(max_digits=8, decimal_places=4, default=0)
    currency = models.CharField(
        max_length=3, default="USD", help_text="ISO 4217 code of the price per comparison, for example USD or EUR."
    )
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
            models.CheckConstraint(condition=Q(max_live_leases__gte=1), name="project_max_live_leases_positive"),
            models.CheckConstraint(
                condition=Q(too_fast_share__gte=0) & Q(too_fast_share__lte=1), name="project_too_fast_share_range"
            ),
            models.CheckConstraint(
                condition=Q(max_upload_mib__gte=1)
                & Q(max_segments_per_upload__gte=1)
                & Q(max_segments__gte=1)
                & Q(max_render_frames_queued__gte=1),
                name="project_quotas_positive",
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

    def get_additional_data(self) -> dict:
        """The project, so its History page finds this row's audit entries (django-auditlog stores it)."""
        return {"project_id": self.pk}

    def clean(self) -> None:
        """Refuse an MJCF model the render workers could not use for this environment's states."""
        super().clean()
        if not self.mjcf_model or self.environment not in SUPPORTED_ENVS:
            return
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


class Membership(models.Model):
    """A person on a project in one role: an annotator admitted to it (with their standing), its PM or an ML engineer.

    The role decides what the person may do on this project (docs/adr/0031-project-tenancy.md):
    PMs run it (pages, admin), PMs and ML engineers use its ML API, annotators label it. Status and
    qualification are the annotator's standing; PM and ML memberships stay active.
    """

    class Role(models.TextChoices):
        ANNOTATOR = "annotator", "Annotator"
        PM = "pm", "Project manager"
        ML_ENGINEER = "ml_engineer", "ML engineer"

    class Status(models.TextChoices):
        ACTIVE = "active", "Active"
        PAUSED = "paused", "Paused"
        REMOVED = "removed", "Removed"

    project = models.ForeignKey(Project, on_delete=models.CASCADE, related_name="memberships")
    user = models.ForeignKey(settings.AUTH_USER_MODEL, on_delete=models.CASCADE, related_name="memberships")
    role = models.CharField(max_length=16, choices=Role.choices, default=Role.ANNOTATOR)
    status = models.CharField(max_length=16, choices=Status.choices, default=Status.ACTIVE)
    status_reason = models.CharField(max_length=300, blank=True)
    qualified_at = models.DateTimeField(
        null=True, blank=True, help_text="When the annotator passed the qualification test."
    )
    admitted_at = models.DateTimeField(auto_now_add=True)
    honeypot_due_in = models.PositiveIntegerField(
        null=True,
        blank=True,
        editable=False,
        help_text="Pairs still to serve before this annotator's next honeypot (drawn at random around "
        "1 / honeypot_rate; empty until their first production pair).",
    )

    class Meta:
        constraints = [
            models.UniqueConstraint(fields=["project", "user"], name="membership_unique"),
            # Only annotators qualify, so only they can be handed production pairs (labeling.sql.MAY_WORK).
            models.CheckConstraint(
                condition=Q(role="annotator") | Q(qualified_at__isnull=True), name="membership_only_annotators_qualify"
            ),
        ]

    def __str__(self) -> str:
        return f"{self.user} in {self.project} ({self.get_role_display()}, {self.status})"

    def get_additional_data(self) -> dict:
        """The project, so its History page finds this row's audit entries (django-auditlog stores it)."""
        return {"project_id": self.project_id}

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
    revoked_at = models.DateTimeField(
        null=True, blank=True, help_text="When a PM revoked the link; it no longer works."
    )
    created_by = models.ForeignKey(settings.AUTH_USER_MODEL, null=True, on_delete=models.SET_NULL, related_name="+")
    created_at = models.DateTimeField(auto_now_add=True)

    class Meta:
        ordering = ["-created_at"]
        constraints = [
            models.CheckConstraint(
                condition=Q(max_uses__isnull=True) | Q(uses__lte=models.F("max_uses")),
                name="invitation_uses_within_max",
            )
        ]

    def __str__(self) -> str:
        return f"invitation to {self.project}" + (f" for {self.email}" if self.email else " (open link)")

    def get_additional_data(self) -> dict:
        """The project, so its History page finds this row's audit entries (django-auditlog stores it)."""
        return {"project_id": self.project_id}
