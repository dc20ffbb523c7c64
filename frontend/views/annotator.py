"""The annotator's pages: sign-up through an invitation, a project's start page, labeling and the qualification test."""

from django.contrib import messages
from django.contrib.auth import login
from django.contrib.auth.decorators import login_required
from django.http import Http404, JsonResponse
from django.shortcuts import get_object_or_404, redirect, render
from django.urls import reverse
from django.views.decorators.http import require_POST

from annotation.access.invitations import annotator_sign_up, invitation_get_usable
from annotation.core.errors import ClipwiseError
from annotation.models import Membership, Project
from frontend.markdown import render_instructions
from frontend.permissions import membership_or_404
from frontend.presenters.label import label_progress, project_criterion
from frontend.presenters.qualification import (
    answer_url_template,
    answered_count,
    next_item_url,
    qualification_needed,
    qualification_wrong_items,
)
from qualification.models import QualificationAttempt
from qualification.services import attempt_answers_shown, attempt_start, attempt_submit, qualification_status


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
                login(request, user, backend="annotation.access.auth_backends.CachedModelBackend")
                messages.success(request, f"Welcome to {invitation.project.name}! Start with the qualification test.")
                return redirect("work", pk=invitation.project.pk)
    return render(request, "frontend/join.html", {"invitation": invitation, "errors": errors, "values": values})


@login_required
def work(request, pk: int):
    """An annotator's start page for a project: instructions, test status, and the way into labeling."""
    project = get_object_or_404(Project, pk=pk)
    membership = membership_or_404(user=request.user, project=project)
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
    removed = Membership.objects.filter(project=project, user=request.user, status=Membership.Status.REMOVED).first()
    if removed is not None:
        # Say what happened and what to do, rather than a bare "not found".
        return render(request, "frontend/label_removed.html", {"project": project, "membership": removed}, status=403)
    membership_or_404(user=request.user, project=project)
    return render(
        request,
        "frontend/label.html",
        {
            "project": project,
            "criterion": project_criterion(project),
            "progress": label_progress(annotator=request.user, project=project),
            "progress_url": reverse("label-progress", args=[project.pk]),
            "instructions_html": render_instructions(project.instructions),
            "next_url": reverse("api-pair-next", args=[project.pk]),
            "submit_url": reverse("api-judgement-submit"),
            "release_url": reverse("api-lease-release"),
            "home_url": reverse("work", args=[project.pk]),
            "qualification_url": reverse("qualification-start", args=[project.pk]),
        },
    )


@login_required
def label_progress_json(request, pk: int):
    """The label page's counts, polled while it waits for work: answered today and pairs still open to this annotator."""
    project = get_object_or_404(Project, pk=pk)
    membership_or_404(user=request.user, project=project)
    return JsonResponse(label_progress(annotator=request.user, project=project))


@login_required
def qualification_start(request, pk: int):
    """GET: what the test is. POST: start or resume an attempt."""
    project = get_object_or_404(Project, pk=pk)
    membership_or_404(user=request.user, project=project)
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
    """The test itself, on the same player as real work: the page holds no item; its script asks for one at a time."""
    attempt = _attempt_for(request, pk, attempt_id)
    if attempt.submitted_at:
        return redirect("qualification-result", pk=pk, attempt_id=attempt.pk)
    return render(
        request,
        "frontend/qualification_take.html",
        {
            "project": attempt.project,
            "attempt": attempt,
            "answered": answered_count(attempt=attempt),
            "next_url": next_item_url(attempt=attempt),
            "answer_url_template": answer_url_template(),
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


@login_required
def qualification_result(request, pk: int, attempt_id: int):
    """The score, and which items were wrong with their explanations (those gold pairs retire for this annotator)."""
    attempt = _attempt_for(request, pk, attempt_id)
    if not attempt.submitted_at:
        return redirect("qualification-take", pk=pk, attempt_id=attempt.pk)
    wrong = qualification_wrong_items(attempt=attempt)
    attempt_answers_shown(attempt=attempt, items=wrong)
    status = qualification_status(annotator=request.user, project=attempt.project)
    needed = qualification_needed(attempt=attempt)
    return render(
        request,
        "frontend/qualification_result.html",
        {"project": attempt.project, "attempt": attempt, "wrong": wrong, "status": status, "needed": needed},
    )
