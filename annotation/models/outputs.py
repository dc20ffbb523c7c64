"""What a project produces: dataset exports and quality snapshots."""

from django.conf import settings
from django.db import models
from django.db.models import Q

from annotation.models.projects import Project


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
    heartbeat_at = models.DateTimeField(
        null=True, blank=True, help_text="The building worker's last sign of life; an old one is taken over."
    )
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


class ExportCounter(models.Model):
    """The last export version handed out for a project: versions only go up, even when exports are deleted.

    annotation.datasets.exports.export_create locks this row (select_for_update) to take the next
    version, so two exports made at once get two versions and a deleted v2 is never made again.
    """

    project = models.OneToOneField(Project, on_delete=models.CASCADE, primary_key=True, related_name="+")
    last_version = models.PositiveIntegerField(default=0)

    def __str__(self) -> str:
        return f"{self.project}: last export v{self.last_version}"


class QualitySnapshot(models.Model):
    """A project's quality figures (agreement, annotator figures, throughput), computed together and reused.

    Refreshed by the default-queue task after new votes and read by the PM dashboard; it is
    current while ``judgement_count`` equals the project's judgements and ``data["version"]`` the layout
    annotation.quality.figures.SNAPSHOT_VERSION (``last_judgement_id`` is recorded, not compared).
    """

    project = models.OneToOneField(Project, on_delete=models.CASCADE, related_name="quality_snapshot")
    judgement_count = models.PositiveIntegerField()
    last_judgement_id = models.BigIntegerField(null=True, blank=True)
    data = models.JSONField(default=dict)
    compute_ms = models.PositiveIntegerField(default=0)
    computed_at = models.DateTimeField()

    def __str__(self) -> str:
        return f"quality of {self.project} at {self.judgement_count} judgements"
