"""Which projects a caller may see: the one tenancy rule of pages, admin, ML API, downloads and tokens.

A person is on a project through a Membership with a role (pm, ml_engineer, annotator). PMs run
their projects, PMs and ML engineers use their projects' ML API, annotators label theirs;
superusers see every project. An API token may be limited to some of its owner's projects.
Anything of a project the caller is not on answers 404, exactly like a project that does not
exist, so ids reveal nothing (docs/adr/0031-project-tenancy.md).

Each check is one subquery inside the query that loads the object: no extra round trip.
"""

from django.db.models import Exists, OuterRef, Q, QuerySet

from annotation.models import ApiToken, Membership, Project

PM = Membership.Role.PM
ML_ENGINEER = Membership.Role.ML_ENGINEER
ANNOTATOR = Membership.Role.ANNOTATOR
#: Roles that may use a project's ML API, its Loop page and its clips' files.
ML_API_ROLES = (PM, ML_ENGINEER)


def token_projects_q(token: ApiToken, *, field: str = "pk") -> Q:
    """Rows whose project (at `field`) the token may reach: any when it names none, else those it names."""
    named = ApiToken.projects.through.objects.filter(apitoken_id=token.pk)
    return Q(~Exists(named)) | Q(**{f"{field}__in": named.values("project_id")})


def project_ids_of(*, user, roles=ML_API_ROLES, token: ApiToken | None = None) -> QuerySet | None:
    """The ids of the projects the caller is on in one of these roles, as a subquery; None means every project."""
    if token is None and getattr(user, "is_superuser", False):
        return None
    if not getattr(user, "is_authenticated", False):
        return Project.objects.none().values("pk")
    if user.is_superuser:
        ids = Project.objects.all()
    else:
        ids = Project.objects.filter(
            Exists(
                Membership.objects.filter(project=OuterRef("pk"), user_id=user.pk, role__in=roles).exclude(
                    status=Membership.Status.REMOVED
                )
            )
        )
    if token is not None:
        ids = ids.filter(token_projects_q(token))
    return ids.values("pk")


def scope_to_projects(queryset: QuerySet, *, user, roles=ML_API_ROLES, token=None, field: str = "project") -> QuerySet:
    """queryset narrowed to rows whose project (reached by `field`, "pk" for projects) the caller is on."""
    ids = project_ids_of(user=user, roles=roles, token=token if isinstance(token, ApiToken) else None)
    if ids is None:
        return queryset
    return queryset.filter(**{f"{field}__in": ids})


def projects_of(*, user, roles=ML_API_ROLES, token=None) -> QuerySet[Project]:
    """The projects the caller is on in one of these roles (all for a superuser), narrowed by a token's list."""
    return scope_to_projects(Project.objects.all(), user=user, roles=roles, token=token, field="pk")


def project_role_grant(*, project: Project, user, role: str) -> Membership:
    """Put a user on a project as its PM or ML engineer (idempotent; an existing membership keeps its role)."""
    membership, _ = Membership.objects.get_or_create(project=project, user=user, defaults={"role": role})
    return membership
