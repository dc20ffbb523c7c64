"""Django admin for reward-model runs and synthetic annotators; PMs start and cancel runs here too."""

from django.contrib import admin, messages
from django.http import HttpResponseRedirect
from django.urls import reverse
from django.utils.html import format_html

from annotation.access.admin_scope import ProjectScopedAdmin
from annotation.core.errors import ClipwiseError
from reward_models.models import RewardModelRun, SyntheticAnnotator
from reward_models.services.runs import run_cancel, run_start
from reward_models.services.synthetic import synthetic_labeling_start, synthetic_project_for


@admin.register(RewardModelRun)
class RewardModelRunAdmin(ProjectScopedAdmin):
    """Runs with progress; adding one starts it through the training service."""

    list_display = ("id", "project", "architecture", "status", "progress", "accuracy", "usable", "created_at", "page")
    list_filter = ("project", "status", "architecture", "usable")
    readonly_fields = (
        "status", "cancel_requested", "epoch", "history", "metrics", "traces", "usable", "label_counts", "data_hash",
        "n_preferences", "bundle_path", "bundle_archive", "error", "created_by", "started_at", "finished_at", "rescored_at",
    )  # fmt: skip
    raw_id_fields = ("base_run", "init_from")
    actions = ["cancel"]

    @admin.display(description="epoch")
    def progress(self, obj: RewardModelRun) -> str:
        return f"{obj.epoch} / {obj.max_epochs}"

    @admin.display(description="held-out accuracy")
    def accuracy(self, obj: RewardModelRun) -> str:
        acc = (obj.metrics or {}).get("eval/accuracy")
        return f"{acc:.1%}" if isinstance(acc, float) else "—"

    @admin.display(description="")
    def page(self, obj: RewardModelRun):
        return format_html('<a href="{}">open</a>', reverse("run-detail", args=[obj.pk]))

    def save_model(self, request, obj, form, change):
        if change:
            return super().save_model(request, obj, form, change)
        try:
            run = run_start(
                project=obj.project, architecture=obj.architecture, user=request.user, ensemble_size=obj.ensemble_size,
                hyperparameters=obj.hyperparameters, label_filter=obj.label_filter, voters=obj.voters, encoder_mode=obj.encoder_mode,
                pretrained_weights=obj.pretrained_weights, base_run=obj.base_run, init_from=obj.init_from,
            )  # fmt: skip
        except ClipwiseError as exc:
            messages.error(request, exc.message)
            obj.pk = None
            return
        obj.pk = run.pk
        obj.refresh_from_db()

    def response_add(self, request, obj, post_url_continue=None):
        if obj.pk is None:
            return HttpResponseRedirect(request.path)
        return super().response_add(request, obj, post_url_continue)

    @admin.action(description="Cancel the chosen runs")
    def cancel(self, request, queryset):
        for run in queryset:
            try:
                run_cancel(run=run)
            except ClipwiseError as exc:
                messages.warning(request, exc.message)


@admin.register(SyntheticAnnotator)
class SyntheticAnnotatorAdmin(ProjectScopedAdmin):
    """Scripted teachers with accounts of their own; PMs start them on a project's reward-model page."""

    project_field = "user__memberships__project"

    list_display = ("user", "teacher", "params", "labels_given", "labels_requested", "note", "created_at")
    list_filter = ("teacher",)
    readonly_fields = ("user", "teacher", "params", "seed", "labels_given", "labels_requested", "note", "created_at")
    actions = ["label_more"]

    def has_add_permission(self, request) -> bool:
        return False  # created with their membership by the service (the "Synthetic annotators" form of a project)

    @admin.action(description="Ask the chosen synthetic annotators for 100 more labels")
    def label_more(self, request, queryset):
        for synthetic in queryset.select_related("user"):
            project = synthetic_project_for(synthetic)
            if project is None:
                messages.warning(request, f"{synthetic.user.username} is not admitted to any project.")
                continue
            try:
                synthetic_labeling_start(project=project, n_labels=100, synthetic=synthetic)
            except ClipwiseError as exc:
                messages.warning(request, exc.message)
            else:
                messages.success(request, f"{synthetic.user.username}: 100 more labels queued on {project.name!r}.")
