"""URLs of the server-rendered pages."""

from django.urls import path

from frontend.views import (
    annotator,
    annotators,
    dashboard,
    exports,
    gold,
    history,
    home,
    invitations,
    loop,
    projects,
    runs,
    tokens,
    uploads,
)

urlpatterns = [
    path("", home.home, name="home"),
    path("join/<str:token>/", annotator.join, name="join"),
    # Project managers: create and run a project without the admin
    path("projects/new/", projects.project_new, name="project-new"),
    path("projects/<int:pk>/settings/", projects.project_edit, name="project-edit"),
    path("projects/<int:pk>/status", projects.project_status, name="project-status"),
    path("markdown/preview", projects.markdown_preview, name="markdown-preview"),
    path("projects/<int:pk>/invitations/", invitations.invitations, name="invitations"),
    path("projects/<int:pk>/invitations/email", invitations.invitations_email, name="invitations-email"),
    path(
        "projects/<int:pk>/invitations/<int:invitation_id>/revoke",
        invitations.invitation_revoke_view,
        name="invitation-revoke",
    ),
    path("projects/<int:pk>/annotators/<int:user_id>/", annotators.annotator_page, name="annotator"),
    path(
        "projects/<int:pk>/annotators/<int:user_id>/status",
        annotators.annotator_status,
        name="annotator-status",
    ),
    path("projects/<int:pk>/upload/", uploads.upload, name="upload"),
    path("projects/<int:pk>/exports/", exports.exports, name="exports"),
    path("projects/<int:pk>/exports/status.json", exports.exports_status, name="exports-status"),
    path("projects/<int:pk>/exports/<int:export_id>/download", exports.export_download, name="export-download"),
    path("projects/<int:pk>/gold/", gold.gold_pool, name="gold-pool"),
    path("projects/<int:pk>/gold/settings", gold.gold_settings, name="gold-settings"),
    path("projects/<int:pk>/gold/<int:gold_id>/retire", gold.gold_retire, name="gold-retire"),
    path("projects/<int:pk>/history/", history.history, name="project-history"),
    path("projects/<int:pk>/", home.project_detail, name="project-detail"),
    path("projects/<int:pk>/progress.json", home.project_progress, name="project-progress"),
    path("projects/<int:pk>/work/", annotator.work, name="work"),
    path("projects/<int:pk>/label/", annotator.label, name="label"),
    path("projects/<int:pk>/label/progress.json", annotator.label_progress_json, name="label-progress"),
    path("projects/<int:pk>/qualification/", annotator.qualification_start, name="qualification-start"),
    path(
        "projects/<int:pk>/qualification/<int:attempt_id>/",
        annotator.qualification_take,
        name="qualification-take",
    ),
    path(
        "projects/<int:pk>/qualification/<int:attempt_id>/submit",
        annotator.qualification_submit,
        name="qualification-submit",
    ),
    path(
        "projects/<int:pk>/qualification/<int:attempt_id>/result",
        annotator.qualification_result,
        name="qualification-result",
    ),
    path("account/api-tokens/", tokens.api_tokens, name="api-tokens"),
    path("account/api-tokens/<int:pk>/revoke", tokens.api_token_revoke, name="api-token-revoke"),
    # The PM dashboard
    path("projects/<int:pk>/dashboard/", dashboard.project_dashboard, name="dashboard"),
    path("projects/<int:pk>/dashboard/settings", dashboard.dashboard_settings, name="dashboard-settings"),
    path("projects/<int:pk>/dashboard/refresh", dashboard.dashboard_refresh, name="dashboard-refresh"),
    path("projects/<int:pk>/dashboard/snapshot.json", dashboard.dashboard_snapshot, name="dashboard-snapshot"),
    path(
        "projects/<int:pk>/dashboard/members/<int:membership_id>",
        dashboard.dashboard_membership,
        name="dashboard-membership",
    ),
    # Reward models
    path("projects/<int:pk>/runs/", runs.project_runs, name="project-runs"),
    path("projects/<int:pk>/runs/status.json", runs.project_runs_status, name="project-runs-status"),
    path("projects/<int:pk>/runs/synthetic", runs.project_synthetic_start, name="project-synthetic-start"),
    path("projects/<int:pk>/loop/", loop.project_loop, name="project-loop"),
    path("runs/<int:pk>/", runs.run_detail, name="run-detail"),
    path("runs/<int:pk>/cancel", runs.run_cancel_view, name="run-cancel"),
    path("runs/<int:pk>/bundle.zip", runs.run_bundle, name="run-bundle"),
]
