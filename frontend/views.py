"""Page views: thin, they call selectors and services and render templates."""

from django.contrib import messages
from django.contrib.admin.views.decorators import staff_member_required
from django.contrib.auth import login
from django.contrib.auth.decorators import login_required
from django.http import Http404, JsonResponse
from django.shortcuts import get_object_or_404, redirect, render
from django.urls import reverse
from django.views.decorators.http import require_POST

from annotation.access.invitations import annotator_sign_up, invitation_get_usable
from annotation.access.roles import PROJECT_MANAGER, user_has_role
from annotation.core.errors import ClipwiseError
from annotation.media.selectors import project_clip_counts, project_clips, project_list_with_progress
from annotation.models import Clip, Membership, Project
from frontend.markdown import render_instructions
from qualification.models import QualificationAttempt
from qualification.services import attempt_start, attempt_submit, qualification_status

CLIPS_PER_PAGE = 60


def _is_pm(user) -> bool:
    return user.is_staff or user_has_role(user, PROJECT_MANAGER)


@login_required
def home(request):
    """PMs see every project with its progress; annotators see the projects they are admitted to."""
    if _is_pm(request.user):
        return render(request, "frontend/home.html", {"projects": project_list_with_progress()})
    memberships = (
        Membership.objects.filter(user=request.user)
        .exclude(status=Membership.Status.REMOVED)
        .select_related("project")
        .order_by("project__name")
    )
    rows = [(m, qualification_status(annotator=request.user, project=m.project)) for m in memberships]
    return render(request, "frontend/annotator_home.html", {"rows": rows})


@staff_member_required
def project_detail(request, pk: int):
    """A project's clip progress and a grid of its ready clips."""
    project = get_object_or_404(Project, pk=pk)
    counts = project_clip_counts(project=project)
    clips = list(project_clips(project=project, status=Clip.Status.READY)[: CLIPS_PER_PAGE + 1])
    return render(
        request,
        "frontend/project_detail.html",
        {"project": project, "counts": counts, "clips": clips[:CLIPS_PER_PAGE], "more": len(clips) > CLIPS_PER_PAGE},
    )


@staff_member_required
def project_progress(request, pk: int):
    """Clip counts by status as JSON, polled by the project page while clips render."""
    project = get_object_or_404(Project, pk=pk)
    return JsonResponse(project_clip_counts(project=project))


def join(request, token: str):
    """Sign up through an invitation link, then go to the project's qualification test."""
    try:
        invitation = invitation_get_usable(token=token)
    except ClipwiseError as exc:
        return render(request, "frontend/join.html", {"fatal": exc.message}, status=404)
    errors: dict[str, str] = {}
    values = {"username": "", "email": invitation.email}
    if request.method == "POST":
        values = {"username": request.POST.get("username", ""), "email": request.POST.get("email", "")}
        password = request.POST.get("password", "")
        if password != request.POST.get("password2", ""):
            errors["password2"] = "The two passwords differ; type the same password twice."
        else:
            try:
                user = annotator_sign_up(
                    token=token, username=values["username"], password=password, email=values["email"]
                )
            except ClipwiseError as exc:
                errors[exc.field or "form"] = exc.message
            else:
                login(request, user)
                messages.success(request, f"Welcome to {invitation.project.name}! Start with the qualification test.")
                return redirect("work", pk=invitation.project.pk)
    return render(request, "frontend/join.html", {"invitation": invitation, "errors": errors, "values": values})


def _membership_or_404(request, project: Project) -> Membership:
    membership = (
        Membership.objects.filter(project=project, user=request.user).exclude(status=Membership.Status.REMOVED).first()
    )
    if membership is None:
        raise Http404("You are not admitted to this project.")
    return membership


@login_required
def work(request, pk: int):
    """An annotator's start page for a project: instructions, test status, and the way into labeling."""
    project = get_object_or_404(Project, pk=pk)
    membership = _membership_or_404(request, project)
    status = qualification_status(annotator=request.user, project=project)
    return render(
        request,
        "frontend/work.html",
        {
            "project": project,
            "membership": membership,
            "status": status,
            "instructions_html": render_instructions(project.instructions),
        },
    )


@login_required
def label(request, pk: int):
    """The comparison page. Whether the annotator may work is checked by the API on every request."""
    project = get_object_or_404(Project, pk=pk)
    _membership_or_404(request, project)
    return render(
        request,
        "frontend/label.html",
        {
            "project": project,
            "instructions_html": render_instructions(project.instructions),
            "next_url": reverse("api-pair-next", args=[project.pk]),
            "submit_url": reverse("api-judgement-submit"),
            "release_url": reverse("api-lease-release"),
            "home_url": reverse("work", args=[project.pk]),
            "qualification_url": reverse("qualification-start", args=[project.pk]),
        },
    )


@login_required
def qualification_start(request, pk: int):
    """GET: what the test is. POST: start or resume an attempt."""
    project = get_object_or_404(Project, pk=pk)
    _membership_or_404(request, project)
    if request.method == "POST":
        try:
            attempt = attempt_start(annotator=request.user, project=project)
        except ClipwiseError as exc:
            messages.error(request, exc.message)
            return redirect("work", pk=project.pk)
        return redirect("qualification-take", pk=project.pk, attempt_id=attempt.pk)
    return redirect("work", pk=project.pk)


def _attempt_for(request, pk: int, attempt_id: int) -> QualificationAttempt:
    attempt = get_object_or_404(QualificationAttempt.objects.select_related("project"), pk=attempt_id, project_id=pk)
    if attempt.annotator_id != request.user.pk:
        raise Http404("No such attempt.")
    return attempt


@login_required
def qualification_take(request, pk: int, attempt_id: int):
    """The test itself: the items on the same player as real work, without any answer."""
    attempt = _attempt_for(request, pk, attempt_id)
    if attempt.submitted_at:
        return redirect("qualification-result", pk=pk, attempt_id=attempt.pk)
    items = []
    for item in attempt.items.select_related("gold__pair__segment_a__clip", "gold__pair__segment_b__clip"):
        pair = item.gold.pair
        a, b = pair.segment_a.clip, pair.segment_b.clip
        left, right = (a, b) if item.left_is_a else (b, a)
        items.append(
            {
                "token": str(item.token),
                "position": item.position,
                "left": {"video": left.video.url, "poster": left.poster.url},
                "right": {"video": right.video.url, "poster": right.poster.url},
                "fps": left.fps,
                "duration_s": left.duration_s,
                "answered": bool(item.choice),
            }
        )
    answer_url = reverse("api-qualification-answer", args=["00000000-0000-0000-0000-000000000000"])
    return render(
        request,
        "frontend/qualification_take.html",
        {
            "project": attempt.project,
            "attempt": attempt,
            "items": items,
            "answer_url_template": answer_url.replace("00000000-0000-0000-0000-000000000000", "{token}"),
            "submit_url": reverse("qualification-submit", args=[pk, attempt.pk]),
            "instructions_html": render_instructions(attempt.project.instructions),
        },
    )


@login_required
@require_POST
def qualification_submit(request, pk: int, attempt_id: int):
    """Score the attempt on the server and show the result."""
    attempt = _attempt_for(request, pk, attempt_id)
    try:
        attempt_submit(annotator=request.user, attempt=attempt)
    except ClipwiseError as exc:
        messages.error(request, exc.message)
        return redirect("qualification-take", pk=pk, attempt_id=attempt.pk)
    return redirect("qualification-result", pk=pk, attempt_id=attempt.pk)


def _screen_label(choice: str, *, left_is_a: bool) -> str:
    """A segment-terms answer as the annotator saw it on screen."""
    if choice in ("a", "b"):
        return "left clip better" if (choice == "a") == left_is_a else "right clip better"
    return {"equal": "about equal", "cant_tell": "can't tell"}.get(choice, choice)


@login_required
def qualification_result(request, pk: int, attempt_id: int):
    """The score, and which items were wrong with their explanations."""
    attempt = _attempt_for(request, pk, attempt_id)
    if not attempt.submitted_at:
        return redirect("qualification-take", pk=pk, attempt_id=attempt.pk)
    wrong = list(attempt.items.filter(correct=False).select_related("gold"))
    for item in wrong:  # the annotator saw left and right, not A and B
        item.answered_label = _screen_label(item.choice, left_is_a=item.left_is_a)
        item.correct_label = _screen_label(item.gold.correct, left_is_a=item.left_is_a)
    status = qualification_status(annotator=request.user, project=attempt.project)
    needed = int(attempt.project.qualification_pass_mark * attempt.total) + 1
    return render(
        request,
        "frontend/qualification_result.html",
        {"project": attempt.project, "attempt": attempt, "wrong": wrong, "status": status, "needed": needed},
    )
