"""Who may open which page: the one project-manager gate, the ML-role gate and the project-membership check."""

from collections.abc import Callable
from functools import wraps

from django.contrib.auth.views import redirect_to_login
from django.http import Http404, HttpRequest, HttpResponse
from django.shortcuts import render

from annotation.access.drf import user_may_use_ml_api
from annotation.access.roles import PROJECT_MANAGER, user_has_role
from annotation.models import Membership, Project

View = Callable[..., HttpResponse]


def user_is_pm(user) -> bool:
    """A project manager: in the "project manager" group, a superuser, or staff."""
    return bool(getattr(user, "is_authenticated", False)) and (user.is_staff or user_has_role(user, PROJECT_MANAGER))


def forbidden(request: HttpRequest, *, message: str, next_step: str) -> HttpResponse:
    """A 403 page that says what was refused and what the user can do about it."""
    return render(request, "frontend/forbidden.html", {"message": message, "next_step": next_step}, status=403)


def _gate(allowed: Callable[[object], bool], *, message: str, next_step: str) -> Callable[[View], View]:
    def decorator(view: View) -> View:
        @wraps(view)
        def wrapper(request: HttpRequest, *args, **kwargs) -> HttpResponse:
            if not request.user.is_authenticated:
                return redirect_to_login(request.get_full_path())
            if not allowed(request.user):
                return forbidden(request, message=message, next_step=next_step)
            return view(request, *args, **kwargs)

        return wrapper

    return decorator


#: Only project managers; visitors go to the login page, others signed in get a 403 page.
pm_required = _gate(
    user_is_pm,
    message="Only project managers can open this page.",
    next_step="If you manage this project, ask an administrator to add you to the “project manager” group.",
)

#: Project managers and ML engineers (the roles that may use the ML API); others get a 403 page.
ml_role_required = _gate(
    user_may_use_ml_api,
    message="API tokens are for project managers and ML engineers.",
    next_step="If you need API access, ask an administrator to give you the “ML engineer” role.",
)


#: Project managers (staff included) and ML engineers: the Loop page, where the ML engineer's agent shows.
pm_or_ml_required = _gate(
    lambda user: user_is_pm(user) or user_may_use_ml_api(user),
    message="Only project managers and ML engineers can open this page.",
    next_step="If you train agents on this project, ask an administrator to give you the “ML engineer” role.",
)


def membership_or_404(*, user, project: Project) -> Membership:
    """The user's membership of the project, unless there is none or it was removed (then 404)."""
    membership = Membership.objects.filter(project=project, user=user).exclude(status=Membership.Status.REMOVED).first()
    if membership is None:
        raise Http404("You are not admitted to this project.")
    return membership
