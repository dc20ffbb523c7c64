"""Creating a project and changing its settings: the PM's project form, pause/resume, and the dashboard's quality settings."""

from decimal import Decimal, InvalidOperation
from typing import Any

from django.core.exceptions import ValidationError
from django.db import transaction

from annotation.access.tenancy import project_role_grant
from annotation.core.errors import ClipwiseError
from annotation.media.quotas import QUOTA_FIELDS, QUOTA_MAXIMA, site_max_upload_mib
from annotation.models import AggregationMethod, Membership, Project
from annotation.quality.snapshot import quality_refresh_soon


def project_quality_settings_update(
    *, project: Project, price_per_comparison: str | Decimal | None = None, aggregation_method: str | None = None
) -> Project:
    """Set a project's price per comparison and/or aggregation method (the PM's dashboard form)."""
    fields = []
    if price_per_comparison is not None:
        try:
            price = Decimal(str(price_per_comparison).strip())
        except InvalidOperation as exc:
            raise ClipwiseError(
                "Enter the price per comparison as a number, for example 0.05.", field="price_per_comparison"
            ) from exc
        if not price.is_finite() or price < 0 or price >= Decimal("10000"):
            raise ClipwiseError(
                "The price per comparison must be between 0 and 9999.9999.", field="price_per_comparison"
            )
        project.price_per_comparison = price.quantize(Decimal("0.0001"))
        fields.append("price_per_comparison")
    if aggregation_method is not None:
        if aggregation_method not in AggregationMethod.values:
            raise ClipwiseError(
                f"aggregation_method must be one of {', '.join(AggregationMethod.values)}.", field="aggregation_method"
            )
        changed = aggregation_method != project.aggregation_method
        project.aggregation_method = aggregation_method
        fields.append("aggregation_method")
    with transaction.atomic():
        if fields:
            project.save(update_fields=fields)
        if aggregation_method is not None and changed:
            # The quality refresh rewrites the preferences in the new method's outcomes (the quality
            # worker, at once): at 600,000 pairs that takes half a minute, too long for a request
            # to hold their rows. Until it has run, exports and training read the old outcomes.
            transaction.on_commit(lambda: quality_refresh_soon(project_id=project.pk, countdown=0))
    return project


#: The settings a PM sets on the project form; everything else keeps its default or is set elsewhere.
PROJECT_FORM_FIELDS = (
    "name",
    "criterion",
    "instructions",
    "votes_per_pair",
    "overlap_fraction",
    "honeypot_rate",
    "qualification_size",
    "qualification_pass_mark",
    "qualification_cooldown_minutes",
    "qualification_max_attempts",
    "lease_minutes",
    "price_per_comparison",
    "currency",
    *QUOTA_FIELDS,
)
#: Set only when the project is created: clips and segments already made depend on them.
PROJECT_CREATE_ONLY_FIELDS = ("environment",)


def _validated_save(project: Project, *, fields: list[str] | None) -> Project:
    """Run the model's checks and save; the first problem becomes a ClipwiseError naming its field."""
    try:
        project.full_clean()
    except ValidationError as exc:
        field, errors = next(iter(exc.message_dict.items()))
        raise ClipwiseError(" ".join(errors), field=None if field == "__all__" else field) from exc
    project.save(update_fields=fields)
    return project


def _apply(project: Project, values: dict[str, Any], allowed: tuple[str, ...]) -> list[str]:
    unknown = sorted(set(values) - set(allowed))
    if unknown:
        raise ClipwiseError(f"These settings cannot be set here: {', '.join(unknown)}.", field=unknown[0])
    for name, value in values.items():
        setattr(project, name, value.strip() if isinstance(value, str) and name != "instructions" else value)
    if "currency" in values:
        project.currency = (project.currency or "").upper()
        if len(project.currency) != 3 or not project.currency.isalpha():
            raise ClipwiseError(
                "Write the currency as its three-letter code, for example USD or EUR.", field="currency"
            )
    for name in set(values) & set(QUOTA_FIELDS):
        _quota_check(name, getattr(project, name))
    if "name" in values and not project.name:
        raise ClipwiseError("Give the project a name.", field="name")
    if "name" in values and Project.objects.filter(name__iexact=project.name).exclude(pk=project.pk).exists():
        raise ClipwiseError(f"A project called {project.name!r} exists already; choose another name.", field="name")
    changed = list(values)
    # A split pair may collect more votes than it needs, never fewer.
    if project.max_votes_per_pair < project.votes_per_pair:
        project.max_votes_per_pair = project.votes_per_pair
        changed.append("max_votes_per_pair")
    return changed


def _quota_check(name: str, value: Any) -> None:
    """A quota is a whole number from 1 to its maximum; the upload quota no larger than the site's limit."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ClipwiseError(f"{name} must be a whole number.", field=name)
    if name == "max_upload_mib":
        top, why = site_max_upload_mib(), " (the site's CLIPWISE_UPLOAD_MAX_BYTES; its operator can raise it)"
    else:
        top, why = QUOTA_MAXIMA[name], ""
    if not 1 <= value <= top:
        raise ClipwiseError(f"{name} must be between 1 and {top:,}{why}.", field=name)


def project_quotas_update(*, project: Project, values: dict[str, Any]) -> Project:
    """Change some of a project's quotas (annotation.media.quotas.QUOTA_FIELDS); they apply to the next upload."""
    changed = _apply(project, values, QUOTA_FIELDS)
    with transaction.atomic():
        return _validated_save(project, fields=changed or None)


def project_create(*, created_by, values: dict[str, Any]) -> Project:
    """A new active project with the PM's settings (PROJECT_FORM_FIELDS and the environment); its creator is its PM."""
    creator = created_by if getattr(created_by, "is_authenticated", False) else None
    project = Project(created_by=creator)
    _apply(project, values, PROJECT_FORM_FIELDS + PROJECT_CREATE_ONLY_FIELDS)
    with transaction.atomic():
        project = _validated_save(project, fields=None)
        if creator is not None:
            project_role_grant(project=project, user=creator, role=Membership.Role.PM)
        return project


def project_update(*, project: Project, values: dict[str, Any]) -> Project:
    """Change a project's settings from the project form; new vote counts apply to pairs sampled afterwards."""
    changed = _apply(project, values, PROJECT_FORM_FIELDS)
    with transaction.atomic():
        return _validated_save(project, fields=changed or None)


def project_set_status(*, project: Project, status: str) -> Project:
    """Pause a project (no pairs are handed out; open leases run out) or make it active again."""
    if status not in (Project.Status.ACTIVE, Project.Status.PAUSED):
        raise ClipwiseError("A project can be paused or made active from this page.", field="status")
    project.status = status
    project.save(update_fields=["status"])  # a save, not an UPDATE: the audit log records who paused it
    return project
