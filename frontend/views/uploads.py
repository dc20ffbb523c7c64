"""Trajectory upload for project managers: a file input whose upload shows its progress, then the new clips render.

The page's ES module (``static/frontend/upload.js``) sends the file with XMLHttpRequest and reads the JSON
answer, then refreshes the list of recent trajectories (when the upload is stored, and again when its clips
are rendered); without JavaScript the form posts normally and the answer is a message on the page.
"""

from django.contrib import messages
from django.db.models import Count, Q
from django.http import HttpRequest, HttpResponse, JsonResponse
from django.shortcuts import redirect, render

from annotation.core.errors import ClipwiseError
from annotation.core.http import error_body, error_headers
from annotation.media.quotas import MIB, quota_usage, upload_max_bytes
from annotation.media.trajectories import trajectory_create_from_upload
from annotation.models import Clip, Trajectory
from frontend.permissions import managed_project_or_404, pm_required

#: Sources a PM can give an uploaded trajectory.
UPLOAD_SOURCES = (Trajectory.Source.UPLOAD, Trajectory.Source.POLICY, Trajectory.Source.TELEOP)


def _wants_json(request: HttpRequest) -> bool:
    return "application/json" in request.headers.get("Accept", "")


@pm_required
def upload(request: HttpRequest, pk: int) -> HttpResponse:
    """The upload page; a POST stores the .npz through the upload service and queues its clips."""
    project = managed_project_or_404(request, pk)
    if request.method == "POST":
        try:
            training_step = request.POST.get("training_step", "").strip()
            if training_step and not training_step.isdigit():
                raise ClipwiseError(
                    "The training step is a whole number; leave it empty if unknown.", field="training_step"
                )
            source = request.POST.get("source", Trajectory.Source.UPLOAD)
            if source not in UPLOAD_SOURCES:
                raise ClipwiseError(f"Choose a source: {', '.join(UPLOAD_SOURCES)}.", field="source")
            file = request.FILES.get("file")
            if file is None:
                raise ClipwiseError("Choose an .npz file to upload.", field="file")
            trajectory = trajectory_create_from_upload(
                project=project,
                fileobj=file,
                source=source,
                policy_name=request.POST.get("policy_name", "").strip()[:200],
                training_step=int(training_step) if training_step else None,
                user=request.user,
            )
        except ClipwiseError as exc:
            if _wants_json(request):
                return JsonResponse(error_body(exc), status=exc.status_code, headers=error_headers(exc))
            messages.error(request, exc.message)
            return redirect("upload", pk=pk)
        segments = trajectory.segments.count()
        text = f"Stored trajectory {trajectory.pk}: {trajectory.length} steps, {segments} segments; their clips are rendering."
        if _wants_json(request):
            return JsonResponse(
                {"trajectory": trajectory.pk, "length": trajectory.length, "segments": segments, "message": text},
                status=201,
            )
        messages.success(request, text)
        return redirect("upload", pk=pk)
    recent = (
        Trajectory.objects.filter(project=project)
        .annotate(
            clips_total=Count("segments__clip"),
            clips_ready=Count("segments__clip", filter=Q(segments__clip__status=Clip.Status.READY)),
            clips_failed=Count("segments__clip", filter=Q(segments__clip__status=Clip.Status.FAILED)),
        )
        .order_by("-id")[:10]
    )
    usage = quota_usage(project=project)
    limits = {  # numbers with thousands separators, as the refusals write them
        "mib": f"{upload_max_bytes(project=project) // MIB:,}",
        "segments_per_upload": f"{project.max_segments_per_upload:,}",
        "seconds_per_upload": f"{project.max_segments_per_upload * project.segment_seconds:,.1f}".removesuffix(".0"),
        "segments": f"{usage['segments']:,} of {project.max_segments:,}",
        "frames": f"{usage['render_frames_queued']:,} of {project.max_render_frames_queued:,}",
    }
    return render(
        request,
        "frontend/pm/upload.html",
        {
            "project": project,
            "sources": [(s, Trajectory.Source(s).label) for s in UPLOAD_SOURCES],
            "recent": recent,
            "limits": limits,
        },
    )
