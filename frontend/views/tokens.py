"""The API tokens page: a PM or ML engineer lists, creates (secret shown once) and revokes their tokens."""

from django.shortcuts import get_object_or_404, redirect, render
from django.views.decorators.http import require_POST

from annotation.access.tokens import token_create, token_revoke, tokens_of
from annotation.core.errors import ClipwiseError
from annotation.models import ApiToken
from frontend.permissions import ml_role_required


@ml_role_required
def api_tokens(request):
    """List the user's tokens; a POST creates one and shows its secret on this response only."""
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


@ml_role_required
@require_POST
def api_token_revoke(request, pk: int):
    """Revoke one of the user's tokens."""
    token = get_object_or_404(ApiToken, pk=pk, user=request.user)
    token_revoke(token=token, by=request.user)
    return redirect("api-tokens")
