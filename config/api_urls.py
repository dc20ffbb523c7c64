"""REST API v1: annotation work, qualification, the ML engineers' endpoints, and the OpenAPI schema and docs."""

from csp.decorators import csp_update
from django.urls import path
from drf_spectacular.views import SpectacularAPIView, SpectacularRedocView, SpectacularSwaggerSplitView

from annotation.api.annotator import JudgementSubmitApi, LeaseReleaseApi, PairNextApi
from annotation.api.ml import datasets, labels, projects, segments, trajectories
from frontend.permissions import pm_or_ml_required
from qualification.apis import ItemAnswerApi, ItemNextApi
from reward_models import apis as run_apis

#: Swagger UI and Redoc write <style> elements and Redoc starts a worker from a blob: the one
#: loosening of the site's CSP (config.settings.base), on these two pages only; scripts stay 'self'
#: (Swagger's init script is a file: SpectacularSwaggerSplitView).
_DOCS_CSP = csp_update({"style-src": ["'unsafe-inline'"], "worker-src": ["blob:"], "img-src": ["data:"]})
#: Redoc's bundle draws Redocly's logo from their CDN with no option to turn it off:
#: frontend/static/frontend/redoc_offline.js points that image at nothing, and the CSP keeps it so.
_REDOC_CSP = _DOCS_CSP

urlpatterns = [
    path("projects/<int:project_id>/next-pair", PairNextApi.as_view(), name="api-pair-next"),
    path("judgements", JudgementSubmitApi.as_view(), name="api-judgement-submit"),
    path("leases/release", LeaseReleaseApi.as_view(), name="api-lease-release"),
    path("qualification/attempts/<int:attempt_id>/next", ItemNextApi.as_view(), name="api-qualification-next"),
    path("qualification/items/<uuid:token>/answer", ItemAnswerApi.as_view(), name="api-qualification-answer"),
    path("schema", SpectacularAPIView.as_view(), name="api-schema"),
    # The reference pages send visitors to the sign-in page first (the schema itself answers 401/403 JSON).
    path(
        "docs",
        pm_or_ml_required(_DOCS_CSP(SpectacularSwaggerSplitView.as_view(url_name="api-schema"))),
        name="api-docs",
    ),
    path(
        "redoc",
        pm_or_ml_required(
            _REDOC_CSP(SpectacularRedocView.as_view(url_name="api-schema", template_name="api_docs/redoc.html"))
        ),
        name="api-redoc",
    ),
]

# ML engineers and project managers (token or session): see annotation/api/ml/ and docs/API.md.
urlpatterns += [
    path("projects", projects.ProjectListApi.as_view(), name="api-project-list"),
    path("projects/<int:project_id>", projects.ProjectDetailApi.as_view(), name="api-project-detail"),
    path("projects/<int:project_id>/quotas", projects.ProjectQuotasApi.as_view(), name="api-project-quotas"),
    path(
        "projects/<int:project_id>/trajectories",
        trajectories.TrajectoryUploadApi.as_view(),
        name="api-trajectory-upload",
    ),
    path("trajectories/<int:trajectory_id>", trajectories.TrajectoryDetailApi.as_view(), name="api-trajectory-detail"),
    path("projects/<int:project_id>/segments", segments.SegmentListApi.as_view(), name="api-segment-list"),
    path("segments/<int:segment_id>", segments.SegmentDetailApi.as_view(), name="api-segment-detail"),
    path("clips/<int:clip_id>", segments.ClipDetailApi.as_view(), name="api-clip-detail"),
    path("clips/<int:clip_id>/<str:file>", segments.ClipFileApi.as_view(), name="api-clip-file"),
    path("projects/<int:project_id>/pairs", labels.PairListApi.as_view(), name="api-pair-list"),
    path("projects/<int:project_id>/queries/next", labels.QueryNextApi.as_view(), name="api-query-next"),
    path("projects/<int:project_id>/judgements", labels.JudgementListApi.as_view(), name="api-judgement-list"),
    path("projects/<int:project_id>/preferences", labels.PreferenceListApi.as_view(), name="api-preference-list"),
    path("projects/<int:project_id>/exports", datasets.ExportListApi.as_view(), name="api-export-list"),
    path("projects/<int:project_id>/exports/start", datasets.ExportStartApi.as_view(), name="api-export-start"),
    path("exports/<int:export_id>", datasets.ExportDetailApi.as_view(), name="api-export-detail"),
    path("exports/<int:export_id>/download", datasets.ExportDownloadApi.as_view(), name="api-export-download"),
    path("projects/<int:project_id>/runs", run_apis.RunListApi.as_view(), name="api-run-list"),
    path("projects/<int:project_id>/runs/start", run_apis.RunStartApi.as_view(), name="api-run-start"),
    path("runs/<int:run_id>", run_apis.RunDetailApi.as_view(), name="api-run-detail"),
    path("runs/<int:run_id>/cancel", run_apis.RunCancelApi.as_view(), name="api-run-cancel"),
    path("runs/<int:run_id>/bundle", run_apis.RunBundleApi.as_view(), name="api-run-bundle"),
]
