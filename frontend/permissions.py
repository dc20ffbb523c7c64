"""Who may open which page: the one project-manager gate, the ML-role gate and the project-membership check."""

from collections.abc import Callable
from functools import wraps

from django.contrib.auth.views import redirect_to_login
from django.db.models import Model, QuerySet
from django.http import Http404, HttpRequest, HttpResponse
from django.shortcuts import get_object_or_404, render

from annotation.access.drf import user_may_use_ml_api
from annotation.access.roles import PROJECT_MANAGER, user_has_role
from annotation.access.tenancy import ML_API_ROLES, PM, projects_of, scope_to_projects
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
    """The user's annotator membership of the project, unless there is none or it was removed (then 404)."""
    membership = (
        Membership.objects.filter(project=project, user=user, role=Membership.Role.ANNOTATOR)
        .exclude(status=Membership.Status.REMOVED)
        .first()
    )
    if membership is None:
        raise Http404("You are not admitted to this project.")
    return membership


# --- Tenancy: a project the caller is not on answers 404, like one that does not exist ------------------


def managed_projects(request: HttpRequest) -> QuerySet[Project]:
    """The projects the signed-in user manages (is PM of); every project for a superuser."""
    return projects_of(user=request.user, roles=(PM,))


def managed_project_or_404(request: HttpRequest, pk: int) -> Project:
    """A project the user manages, else 404 (whether it exists or not)."""
    return get_object_or_404(managed_projects(request), pk=pk)


def managed_or_404(request: HttpRequest, queryset: QuerySet, *, field: str = "project", **lookup) -> Model:
    """One row of a project the user manages (its project reached by `field`), else 404."""
    return get_object_or_404(scope_to_projects(queryset, user=request.user, roles=(PM,), field=field), **lookup)


def ml_project_or_404(request: HttpRequest, pk: int) -> Project:
    """A project the user is PM or ML engineer of, else 404."""
    return get_object_or_404(projects_of(user=request.user, roles=ML_API_ROLES), pk=pk)
