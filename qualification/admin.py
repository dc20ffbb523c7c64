"""Django admin for gold pairs and qualification attempts (PMs see every attempt)."""

from django.contrib import admin

from annotation.access.admin_scope import ProjectScopedAdmin
from qualification.models import (
    GoldPair,
    GoldPoolSettings,
    Honeypot,
    HoneypotAnswer,
    QualificationAttempt,
    QualificationItem,
)


@admin.register(GoldPair)
class GoldPairAdmin(ProjectScopedAdmin):
    """Pairs with a known answer."""

    project_field = "pair__project"

    list_display = ("id", "pair", "use", "correct", "explanation", "active", "created_at")
    list_filter = ("pair__project", "use", "active", "correct")
    raw_id_fields = ("pair",)


@admin.register(GoldPoolSettings)
class GoldPoolSettingsAdmin(ProjectScopedAdmin):
    """How many gold pairs one clip of a project may appear in."""

    list_display = ("project", "gold_clip_reuse")


class ItemInline(admin.TabularInline):
    model = QualificationItem
    extra = 0
    can_delete = False
    fields = ("position", "gold", "left_is_a", "choice", "correct", "decision_ms", "answered_at")
    readonly_fields = fields


@admin.register(QualificationAttempt)
class QualificationAttemptAdmin(ProjectScopedAdmin):
    """Every attempt with its items and score."""

    list_display = ("annotator", "project", "number", "correct_count", "total", "passed", "started_at", "submitted_at")
    list_filter = ("project", "passed")
    search_fields = ("annotator__username",)
    inlines = [ItemInline]
    readonly_fields = (
        "project",
        "annotator",
        "number",
        "correct_count",
        "total",
        "accuracy",
        "passed",
        "started_at",
        "submitted_at",
    )


@admin.register(Honeypot)
class HoneypotAdmin(ProjectScopedAdmin):
    """Gold pairs served as production work."""

    project_field = "pair__project"

    list_display = ("id", "pair", "gold")
    list_filter = ("pair__project",)
    raw_id_fields = ("pair", "gold")


@admin.register(HoneypotAnswer)
class HoneypotAnswerAdmin(ProjectScopedAdmin):
    """Every honeypot answer, right or wrong."""

    list_display = ("annotator", "project", "honeypot", "correct", "created_at")
    list_filter = ("project", "correct")
    search_fields = ("annotator__username",)
    raw_id_fields = ("judgement", "honeypot", "annotator")
    readonly_fields = ("judgement", "honeypot", "project", "annotator", "correct", "created_at")

    def has_add_permission(self, request):
        return False
