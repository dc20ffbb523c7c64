"""The gold pool page for project managers: the pool health check, gold pairs by pool, making one from two clips, retiring one.

Only project managers get in (``frontend.permissions.pm_required``). Writes go through
``qualification.services`` (``gold_pair_create``, ``gold_pair_retire``, ``gold_pool_settings_set``);
the page's ES module (``static/frontend/gold.js``) plays the two picked clips side by side.
"""

from django.contrib import messages
from django.http import HttpRequest, HttpResponse
from django.shortcuts import redirect, render
from django.views.decorators.http import require_POST

from annotation.core.errors import ClipwiseError
from annotation.models import Clip
from frontend.forms import GOLD_CORRECT, GoldReuseForm
from frontend.permissions import managed_or_404, managed_project_or_404, pm_required
from frontend.presenters.gold import gold_page_context, gold_pair_form
from qualification.models import GoldPair
from qualification.services import gold_pair_create, gold_pair_retire, gold_pool_settings_set

TEMPLATE = "frontend/pm/gold.html"


@pm_required
def gold_pool(request: HttpRequest, pk: int) -> HttpResponse:
    """The gold pool page; a POST makes a gold pair from the two picked clips (errors beside their fields)."""
    project = managed_project_or_404(request, pk)
    if request.method != "POST":
        return render(request, TEMPLATE, gold_page_context(project=project))
    form = gold_pair_form(project=project, data=request.POST)
    if form.is_valid():
        data = form.cleaned_data
        clips = {
            c.pk: c
            for c in Clip.objects.filter(
                pk__in=[data["left"], data["right"]], segment__project=project, status=Clip.Status.READY
            ).select_related("segment")
        }
        try:
            for side in ("left", "right"):
                if data[side] not in clips:
                    raise ClipwiseError(
                        f"Clip {data[side]} is not a rendered clip of this project; pick one from the list.", field=side
                    )
            gold = gold_pair_create(
                project=project,
                segment_a=clips[data["left"]].segment,
                segment_b=clips[data["right"]].segment,
                correct=GOLD_CORRECT[data["better"]],
                explanation=data["explanation"],
                use=data["use"],
                user=request.user,
            )
        except ClipwiseError as exc:
            field = {"segment_a": "left", "segment_b": "right"}.get(exc.field or "", exc.field)
            form.add_error(field if field in form.fields else None, exc.message)
        else:
            messages.success(
                request, f"Gold pair {gold.pk} is in the {gold.get_use_display().lower()} pool from now on."
            )
            return redirect("gold-pool", pk=pk)
    return render(request, TEMPLATE, gold_page_context(project=project, form=form), status=400)


@require_POST
@pm_required
def gold_retire(request: HttpRequest, pk: int, gold_id: int) -> HttpResponse:
    """Retire a gold pair of the project: never served again; its history stays on the page."""
    gold = managed_or_404(request, GoldPair.objects.all(), field="pair__project", pk=gold_id, pair__project_id=pk)
    if gold.retired_at is not None:
        messages.info(request, f"Gold pair {gold.pk} was retired already.")
        return redirect("gold-pool", pk=pk)
    result = gold_pair_retire(gold=gold, user=request.user)
    text = f"Gold pair {gold.pk} is retired: it is never served again."
    if result.honeypots_closed:
        text += f" {result.honeypots_closed} honeypot pair{'s' if result.honeypots_closed != 1 else ''} waiting to be served were closed."
    if result.items_replaced or result.items_dropped:
        text += f" Open tests that held it: {result.items_replaced} item(s) replaced, {result.items_dropped} dropped."
    messages.success(request, text)
    return redirect("gold-pool", pk=pk)


@require_POST
@pm_required
def gold_settings(request: HttpRequest, pk: int) -> HttpResponse:
    """Set how many gold pairs one clip of the project may be in."""
    project = managed_project_or_404(request, pk)
    form = GoldReuseForm(request.POST)
    if form.is_valid():
        try:
            gold_pool_settings_set(project=project, gold_clip_reuse=form.cleaned_data["gold_clip_reuse"])
        except ClipwiseError as exc:
            form.add_error("gold_clip_reuse", exc.message)
        else:
            n = form.cleaned_data["gold_clip_reuse"]
            messages.success(request, f"A clip may now be in {n} gold pair{'s' if n != 1 else ''}.")
            return redirect("gold-pool", pk=pk)
    return render(request, TEMPLATE, gold_page_context(project=project, reuse_form=form), status=400)
