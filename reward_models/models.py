"""Reward-model training runs, their bundles, and the synthetic annotators that label before people do."""

from django.conf import settings
from django.db import models
from django.db.models import Q

from annotation.models import Project, Trajectory


class RewardModelRun(models.Model):
    """One Bradley-Terry training run on a project's preferences, and what it produced."""

    class Architecture(models.TextChoices):
        MLP = "mlp", "MLP 256-256-1 on observation and action"
        RESNET18 = "resnet18", "ResNet-18 encoder + MLP head on frames"

    class EncoderMode(models.TextChoices):
        FROZEN = "frozen", "Frozen (embeddings computed once per clip)"
        FINETUNE = "finetune", "Fine-tuned"

    class Status(models.TextChoices):
        QUEUED = "queued", "Queued"
        RUNNING = "running", "Running"
        SUCCEEDED = "succeeded", "Succeeded"
        FAILED = "failed", "Failed"
        CANCELLED = "cancelled", "Cancelled"

    ACTIVE_STATUSES = (Status.QUEUED, Status.RUNNING)

    project = models.ForeignKey(Project, on_delete=models.CASCADE, related_name="reward_runs")
    architecture = models.CharField(max_length=16, choices=Architecture.choices, default=Architecture.MLP)
    encoder_mode = models.CharField(max_length=16, choices=EncoderMode.choices, default=EncoderMode.FROZEN)
    pretrained_weights = models.CharField(
        max_length=500, blank=True, help_text="Local path of ImageNet ResNet-18 weights (.pth); nothing is downloaded."
    )
    ensemble_size = models.PositiveSmallIntegerField(default=3)
    hyperparameters = models.JSONField(
        default=dict, blank=True, help_text="TrainConfig overrides (lr, batch_size, ...)."
    )
    label_filter = models.CharField(
        max_length=16, choices=[("majority", "Majority"), ("unanimous", "Unanimous only")], default="majority"
    )
    voters = models.CharField(
        max_length=16,
        choices=[
            ("all", "Everyone's labels"),
            ("human", "People's labels only"),
            ("synthetic", "Synthetic labels only"),
        ],
        default="all",
        help_text="Train on pairs labelled by anyone, only by people, or only by synthetic annotators.",
    )
    base_run = models.ForeignKey(
        "self", null=True, blank=True, on_delete=models.PROTECT, related_name="+",
        help_text="Frozen base model whose reward is added as a bias (composite reward).",
    )  # fmt: skip
    init_from = models.ForeignKey(
        "self", null=True, blank=True, on_delete=models.PROTECT, related_name="+",
        help_text="Start from this run and train only the head (fine-tuning).",
    )  # fmt: skip
    status = models.CharField(max_length=16, choices=Status.choices, default=Status.QUEUED, db_index=True)
    cancel_requested = models.BooleanField(default=False)
    epoch = models.PositiveIntegerField(default=0)
    max_epochs = models.PositiveIntegerField(default=100)
    history = models.JSONField(default=list, blank=True, help_text="Per-epoch metrics, appended as training goes.")
    metrics = models.JSONField(default=dict, blank=True, help_text="Evaluation of the finished run.")
    traces = models.JSONField(default=list, blank=True, help_text="Reward traces of 20 segments spanning good and bad.")
    usable = models.BooleanField(
        default=False,
        help_text="Held-out accuracy above 75%, or no worse than its usable start run on the new held-out pairs.",
    )
    label_counts = models.JSONField(default=dict, blank=True)
    data_hash = models.CharField(max_length=64, blank=True)
    n_preferences = models.PositiveIntegerField(
        default=0, help_text="Usable preferences when the run started; the pairs it trained on once it succeeded."
    )
    rescored_at = models.DateTimeField(
        null=True, blank=True, help_text="When this run's ensemble re-scored the project's queue (active selection)."
    )
    bundle_path = models.CharField(max_length=300, blank=True, help_text="Storage prefix of the bundle's files.")
    bundle_archive = models.CharField(max_length=300, blank=True, help_text="Storage name of the bundle's zip.")
    bundle_sha256 = models.CharField(max_length=64, blank=True, help_text="SHA-256 of the bundle's zip.")
    error = models.TextField(blank=True)
    created_by = models.ForeignKey(
        settings.AUTH_USER_MODEL, null=True, blank=True, on_delete=models.SET_NULL, related_name="+"
    )
    created_at = models.DateTimeField(auto_now_add=True)
    started_at = models.DateTimeField(null=True, blank=True)
    heartbeat_at = models.DateTimeField(
        null=True, blank=True, help_text="The training worker's last sign of life; an old one is taken over."
    )
    finished_at = models.DateTimeField(null=True, blank=True)

    class Meta:
        ordering = ["-created_at"]
        constraints = [
            models.UniqueConstraint(
                fields=["project"], condition=Q(status__in=["queued", "running"]), name="one_active_run_per_project"
            ),
            models.CheckConstraint(
                condition=Q(ensemble_size__gte=1) & Q(ensemble_size__lte=16), name="run_ensemble_size_range"
            ),
            models.CheckConstraint(condition=~Q(status="failed") | ~Q(error=""), name="run_failed_has_error"),
        ]

    def __str__(self) -> str:
        return f"run {self.pk} on {self.project} ({self.architecture}, {self.status})"

    def get_additional_data(self) -> dict:
        """The project, so its History page finds this run's audit entries (django-auditlog stores it)."""
        return {"project_id": self.project_id}

    @property
    def finished(self) -> bool:
        """Whether the run has stopped for good."""
        return self.status in (self.Status.SUCCEEDED, self.Status.FAILED, self.Status.CANCELLED)


class SyntheticAnnotator(models.Model):
    """A scripted B-Pref teacher with an account of its own, labeling through the judgement service."""

    class Teacher(models.TextChoices):
        ORACLE = "oracle", "Oracle"
        MISTAKE = "mistake", "Mistake (flips with probability e)"
        NOISY = "noisy", "Noisy (Boltzmann, temperature)"
        EQUAL = "equal", "Equal (ties under a threshold)"
        SKIP = "skip", "Skip (can't tell below a threshold)"
        MYOPIC = "myopic", "Myopic (discounted)"

    user = models.OneToOneField(settings.AUTH_USER_MODEL, on_delete=models.CASCADE, related_name="synthetic")
    teacher = models.CharField(max_length=16, choices=Teacher.choices)
    params = models.JSONField(default=dict, blank=True, help_text='Teacher parameters, e.g. {"eps": 0.1}.')
    seed = models.BigIntegerField(default=0)
    labels_given = models.PositiveIntegerField(default=0, help_text="Judgements it has submitted.")
    labels_requested = models.PositiveIntegerField(
        default=0, help_text="Labels asked of it so far, less those it could not give (it stopped early)."
    )
    note = models.CharField(max_length=300, blank=True, help_text="How its last labeling task ended.")
    created_at = models.DateTimeField(auto_now_add=True)

    def __str__(self) -> str:
        return f"synthetic {self.teacher} ({self.user.username})"

    @property
    def description(self) -> str:
        """The teacher and its parameters, e.g. "mistake (eps 0.3)"."""
        params = ", ".join(f"{k} {v:g}" for k, v in sorted(self.params.items()) if isinstance(v, (int, float)))
        return f"{self.teacher} ({params})" if params else self.teacher

    @property
    def busy(self) -> bool:
        """Whether labels it was asked for are still to come."""
        return self.labels_given < self.labels_requested


class RolloutScore(models.Model):
    """A run's learned return of one uploaded rollout (a trajectory with a training step): the Loop page's curve."""

    run = models.ForeignKey(RewardModelRun, on_delete=models.CASCADE, related_name="rollout_scores")
    trajectory = models.ForeignKey(Trajectory, on_delete=models.CASCADE, related_name="rollout_scores")
    learned_return = models.FloatField(
        help_text="Sum over the rollout's steps of the ensemble-mean reward, normalized as the bundle does."
    )
    steps = models.PositiveIntegerField(help_text="Steps scored (the trajectory's length).")
    created_at = models.DateTimeField(auto_now_add=True)

    class Meta:
        ordering = ["run_id", "trajectory_id"]
        constraints = [models.UniqueConstraint(fields=["trajectory", "run"], name="rollout_score_once_per_run")]

    def __str__(self) -> str:
        return f"run {self.run_id} on trajectory {self.trajectory_id}: {self.learned_return:.3g}"
