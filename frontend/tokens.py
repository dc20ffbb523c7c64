"""The API tokens page: a PM or ML engineer lists, creates (secret shown once) and revokes their tokens."""

from django.contrib.auth.decorators import login_required
from django.core.exceptions import PermissionDenied
from django.shortcuts import get_object_or_404, redirect, render
from django.views.decorators.http import require_POST

from annotation.access.drf import user_may_use_ml_api
from annotation.access.tokens import token_create, token_revoke, tokens_of
from annotation.core.errors import ClipwiseError
from annotation.models import ApiToken


def _require_role(user) -> None:
    if not user_may_use_ml_api(user):
        raise PermissionDenied("API tokens are for project managers and ML engineers.")


@login_required
def api_tokens(request):
    """List the user's tokens; a POST creates one and shows its secret on this response only."""
    _require_role(request.user)
    context: dict = {"error": None, "secret": None, "created": None, "name": ""}
    if request.method == "POST":
        context["name"] = request.POST.get("name", "")
        try:
            token, secret = token_create(
                user=request.user,
                name=context["name"],
                can_read="read" in request.POST.getlist("scopes"),
                can_write="write" in request.POST.getlist("scopes"),
            )
        except ClipwiseError as exc:
            context["error"] = exc.message
        else:
            context.update(secret=secret, created=token, name="")
    context["tokens"] = tokens_of(user=request.user)
    response = render(request, "frontend/api_tokens.html", context, status=400 if context["error"] else 200)
    response["Cache-Control"] = "no-store"  # the secret must not be cached
    return response


@login_required
@require_POST
def api_token_revoke(request, pk: int):
    """Revoke one of the user's tokens."""
    _require_role(request.user)
    token = get_object_or_404(ApiToken, pk=pk, user=request.user)
    token_revoke(token=token, by=request.user)
    return redirect("api-tokens")
