"""What annotators watch: Trajectory (an uploaded or rolled-out run), Segment (a window of it), Clip (its video)."""

import uuid

from django.conf import settings
from django.db import models
from django.db.models import Q

from annotation.models.projects import Project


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
    claimed_at = models.DateTimeField(null=True, blank=True, help_text="When a worker last claimed the render.")
    heartbeat_at = models.DateTimeField(
        null=True, blank=True, help_text="The rendering worker's last sign of life; an old one is taken over."
    )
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


class RenderTurn(models.Model):
    """When a render turn last went to a project: the next turn goes to the project served longest ago.

    Its own row, not a field on Project: an upload holds the project's row lock while it cuts its
    segments, and a render worker must not wait on that to record its turn.
    """

    project = models.OneToOneField(Project, on_delete=models.CASCADE, primary_key=True, related_name="render_turn")
    served_at = models.DateTimeField()

    def __str__(self) -> str:
        return f"render turn of project {self.project_id} at {self.served_at:%Y-%m-%d %H:%M:%S}"
