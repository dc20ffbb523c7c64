"""The API tokens page: a PM or ML engineer lists, creates (secret shown once) and revokes their tokens.

Creating is post/redirect/get: the POST stores the new secret in the session and redirects; the
GET after it takes the secret out of the session and shows it, so a reload neither makes a
second token nor shows the secret again.
"""

from django.shortcuts import get_object_or_404, redirect, render
from django.views.decorators.http import require_POST

from annotation.access.tenancy import projects_of
from annotation.access.tokens import token_create, token_revoke, tokens_of
from annotation.core.errors import ClipwiseError
from annotation.models import ApiToken
from frontend.permissions import ml_role_required

#: Session key of a secret just created, waiting for the page after the redirect.
NEW_SECRET = "api_token_new_secret"


def _ids(values: list[str]) -> list[int]:
    """The project ids ticked on the form (anything else is no project: the service refuses it)."""
    return [int(v) if v.isdigit() else 0 for v in values]


@ml_role_required
def api_tokens(request):
    """List the user's tokens; a POST creates one and redirects to this page, which shows its secret once."""
    context: dict = {"error": None, "secret": None, "created": None, "name": ""}
    if request.method == "POST":
        context["name"] = request.POST.get("name", "")
        try:
            token, secret = token_create(
                user=request.user,
                name=context["name"],
                can_read="read" in request.POST.getlist("scopes"),
                can_write="write" in request.POST.getlist("scopes"),
                project_ids=_ids(request.POST.getlist("projects")),
            )
        except ClipwiseError as exc:
            context["error"] = exc.message
        else:
            request.session[NEW_SECRET] = {"id": token.pk, "secret": secret}
            return redirect("api-tokens")
    else:
        new = request.session.pop(NEW_SECRET, None)
        if new:
            context["created"] = ApiToken.objects.filter(pk=new["id"], user=request.user).first()
            context["secret"] = new["secret"] if context["created"] else None
    context["tokens"] = tokens_of(user=request.user)
    context["projects"] = projects_of(user=request.user).order_by("name")
    context["chosen"] = set(_ids(request.POST.getlist("projects"))) if request.method == "POST" else set()
    response = render(request, "frontend/api_tokens.html", context, status=400 if context["error"] else 200)
    response["Cache-Control"] = "no-store"  # the secret must not be cached
    return response


@ml_role_required
@require_POST
def api_token_revoke(request, pk: int):
    """Revoke one of the user's tokens (the page asks for a confirmation first)."""
    token = get_object_or_404(ApiToken, pk=pk, user=request.user)
    token_revoke(token=token, by=request.user)
    return redirect("api-tokens")
