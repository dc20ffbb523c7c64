"""Gold pairs with known answers, and qualification attempts scored only on the server."""

import uuid

from django.conf import settings
from django.db import models
from django.db.models import Q

from annotation.models import Choice, Pair, Project


class GoldPair(models.Model):
    """A pair whose answer is known and obvious, with a one-line explanation shown after a test."""

    pair = models.OneToOneField(Pair, on_delete=models.CASCADE, related_name="gold")
    correct = models.CharField(max_length=16, choices=[c for c in Choice.choices if c[0] != Choice.CANT_TELL])
    explanation = models.CharField(max_length=300)
    active = models.BooleanField(default=True, help_text="Used in qualification tests and as a honeypot source.")
    created_by = models.ForeignKey(settings.AUTH_USER_MODEL, null=True, blank=True, on_delete=models.SET_NULL, related_name="+")
    created_at = models.DateTimeField(auto_now_add=True)

    def __str__(self) -> str:
        return f"gold pair {self.pk} ({self.get_correct_display()})"


class QualificationAttempt(models.Model):
    """One sitting of the qualification test: the project's size of gold items, scored on submit."""

    project = models.ForeignKey(Project, on_delete=models.CASCADE, related_name="qualification_attempts")
    annotator = models.ForeignKey(settings.AUTH_USER_MODEL, on_delete=models.CASCADE, related_name="qualification_attempts")
    number = models.PositiveSmallIntegerField(help_text="1 for the first attempt, 2 for the first retry, ...")
    started_at = models.DateTimeField(auto_now_add=True)
    submitted_at = models.DateTimeField(null=True, blank=True)
    correct_count = models.PositiveSmallIntegerField(null=True, blank=True)
    total = models.PositiveSmallIntegerField()
    accuracy = models.FloatField(null=True, blank=True)
    passed = models.BooleanField(null=True, blank=True)

    class Meta:
        ordering = ["-started_at"]
        constraints = [
            models.UniqueConstraint(fields=["project", "annotator", "number"], name="attempt_unique_number"),
            models.UniqueConstraint(
                fields=["project", "annotator"], condition=Q(submitted_at__isnull=True), name="attempt_one_open"
            ),
        ]

    def __str__(self) -> str:
        state = "open" if self.submitted_at is None else ("passed" if self.passed else "failed")
        return f"{self.annotator} attempt {self.number} on {self.project} ({state})"


class QualificationItem(models.Model):
    """One comparison of an attempt, in its shown order, answered in segment terms."""

    attempt = models.ForeignKey(QualificationAttempt, on_delete=models.CASCADE, related_name="items")
    gold = models.ForeignKey(GoldPair, on_delete=models.PROTECT, related_name="+")
    position = models.PositiveSmallIntegerField()
    token = models.UUIDField(default=uuid.uuid4, unique=True, editable=False)
    left_is_a = models.BooleanField()
    choice = models.CharField(max_length=16, choices=Choice.choices, blank=True)
    decision_ms = models.PositiveIntegerField(null=True, blank=True)
    answered_at = models.DateTimeField(null=True, blank=True)
    correct = models.BooleanField(null=True, blank=True)

    class Meta:
        ordering = ["position"]
        constraints = [
            models.UniqueConstraint(fields=["attempt", "position"], name="item_unique_position"),
            models.UniqueConstraint(fields=["attempt", "gold"], name="item_unique_gold"),
        ]

    def __str__(self) -> str:
        return f"item {self.position} of {self.attempt}"
