"""API tokens of ML engineers and project managers."""

from django.conf import settings
from django.db import models
from django.db.models import Q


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
    projects = models.ManyToManyField(
        "annotation.Project",
        blank=True,
        related_name="+",
        help_text="Empty: every project of the token's owner. Else only these (of those the owner is on).",
    )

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
