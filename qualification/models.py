"""Gold pairs with known answers, qualification attempts scored only on the server, and honeypots during work."""

import uuid

from django.conf import settings
from django.db import models
from django.db.models import Q

from annotation.models import Choice, Judgement, Pair, Project


class GoldPair(models.Model):
    """A pair whose answer is known and obvious, with a one-line explanation shown after a test.

    Each gold pair belongs to one pool: the qualification test draws only from the qualification
    pool, honeypots only from the honeypot pool, so an annotator who has seen the test does not
    recognise a honeypot.
    """

    class Use(models.TextChoices):
        QUALIFICATION = "qualification", "Qualification test"
        HONEYPOT = "honeypot", "Honeypot during work"

    pair = models.OneToOneField(Pair, on_delete=models.CASCADE, related_name="gold")
    correct = models.CharField(max_length=16, choices=[c for c in Choice.choices if c[0] != Choice.CANT_TELL])
    explanation = models.CharField(max_length=300)
    use = models.CharField(
        max_length=16,
        choices=Use.choices,
        default=Use.QUALIFICATION,
        help_text="The pool it is drawn from: the qualification test or honeypots; never both.",
    )
    active = models.BooleanField(default=True, help_text="Drawn from its pool (test items or honeypots).")
    retired_at = models.DateTimeField(
        null=True, blank=True, help_text="When a PM retired it: never served again; its row and answers are kept."
    )
    retired_by = models.ForeignKey(
        settings.AUTH_USER_MODEL, null=True, blank=True, on_delete=models.SET_NULL, related_name="+"
    )
    created_by = models.ForeignKey(
        settings.AUTH_USER_MODEL, null=True, blank=True, on_delete=models.SET_NULL, related_name="+"
    )
    created_at = models.DateTimeField(auto_now_add=True)

    class Meta:
        indexes = [models.Index(fields=["use", "active"], name="goldpair_pool_idx")]

    def __str__(self) -> str:
        return f"gold pair {self.pk} ({self.get_correct_display()}, {self.use})"

    def get_additional_data(self) -> dict:
        """The project, so its History page finds this row's audit entries (django-auditlog stores it)."""
        return {"project_id": Pair.objects.filter(pk=self.pair_id).values_list("project_id", flat=True).first()}


class GoldPoolSettings(models.Model):
    """A project's rules for its gold pools (one row per project; a project without one uses the defaults)."""

    project = models.OneToOneField(Project, on_delete=models.CASCADE, related_name="gold_pool_settings")
    gold_clip_reuse = models.PositiveSmallIntegerField(
        default=1,
        help_text="How many gold pairs (test and honeypot pools together) one clip may appear in. 1: a clip is in "
        "at most one gold pair, so a clip seen twice gives nothing away.",
    )

    class Meta:
        verbose_name = "gold pool settings"
        verbose_name_plural = "gold pool settings"
        constraints = [models.CheckConstraint(condition=Q(gold_clip_reuse__gte=1), name="gold_clip_reuse_positive")]

    def __str__(self) -> str:
        return f"gold pool settings of {self.project}"

    def get_additional_data(self) -> dict:
        """The project, so its History page finds this row's audit entries (django-auditlog stores it)."""
        return {"project_id": self.project_id}


class QualificationAttempt(models.Model):
    """One sitting of the qualification test: the project's size of gold items, scored on submit."""

    project = models.ForeignKey(Project, on_delete=models.CASCADE, related_name="qualification_attempts")
    annotator = models.ForeignKey(
        settings.AUTH_USER_MODEL, on_delete=models.CASCADE, related_name="qualification_attempts"
    )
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
    """One comparison of an attempt, in its shown order, answered in segment terms.

    Items are served one at a time (``served_at``), each after the previous one is answered; only
    a served, unanswered item's clips can be fetched. ``answer_shown_at`` is set when a result page
    showed its right answer: that gold pair is then retired for this annotator.
    """

    attempt = models.ForeignKey(QualificationAttempt, on_delete=models.CASCADE, related_name="items")
    gold = models.ForeignKey(GoldPair, on_delete=models.PROTECT, related_name="+")
    position = models.PositiveSmallIntegerField()
    token = models.UUIDField(default=uuid.uuid4, unique=True, editable=False)
    left_is_a = models.BooleanField()
    choice = models.CharField(max_length=16, choices=Choice.choices, blank=True)
    served_at = models.DateTimeField(null=True, blank=True, help_text="When the page was given this item.")
    answer_shown_at = models.DateTimeField(
        null=True, blank=True, help_text="When a result page showed its answer (the gold pair is retired for them)."
    )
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


class Honeypot(models.Model):
    """A gold pair served as production work: a Pair of kind honeypot on the gold pair's segments, in its order."""

    pair = models.OneToOneField(Pair, on_delete=models.CASCADE, related_name="honeypot")
    gold = models.ForeignKey(GoldPair, on_delete=models.CASCADE, related_name="honeypots")

    def __str__(self) -> str:
        return f"honeypot pair {self.pair_id} (gold pair {self.gold_id})"


class HoneypotAnswer(models.Model):
    """One judgement on a honeypot, scored against its gold answer when it was submitted."""

    judgement = models.OneToOneField(Judgement, on_delete=models.CASCADE, related_name="honeypot_answer")
    honeypot = models.ForeignKey(Honeypot, on_delete=models.CASCADE, related_name="answers")
    project = models.ForeignKey(Project, on_delete=models.CASCADE, related_name="+")
    annotator = models.ForeignKey(settings.AUTH_USER_MODEL, on_delete=models.CASCADE, related_name="honeypot_answers")
    correct = models.BooleanField()
    created_at = models.DateTimeField(help_text="When the judgement was submitted.")

    class Meta:
        indexes = [models.Index(fields=["project", "annotator", "judgement"], name="honeypot_answer_recent_idx")]

    def __str__(self) -> str:
        return f"{self.annotator} on {self.honeypot}: {'right' if self.correct else 'wrong'}"


class HoneypotStanding(models.Model):
    """Which of an annotator's honeypot answers count towards the next check on a project.

    When a PM lifts a honeypot pause, the count starts over from the annotator's next answer.
    """

    project = models.ForeignKey(Project, on_delete=models.CASCADE, related_name="+")
    annotator = models.ForeignKey(settings.AUTH_USER_MODEL, on_delete=models.CASCADE, related_name="+")
    counted_from = models.BigIntegerField(
        null=True, blank=True, help_text="Answers to judgements with a smaller id do not count (a pause was lifted)."
    )
    paused_at = models.DateTimeField(null=True, blank=True, help_text="When the honeypot check last paused them.")

    class Meta:
        constraints = [models.UniqueConstraint(fields=["project", "annotator"], name="honeypot_standing_unique")]

    def __str__(self) -> str:
        return f"{self.annotator} on {self.project} honeypots"
