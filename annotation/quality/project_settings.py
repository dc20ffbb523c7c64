"""Changing a project's quality settings (aggregation method, flags) from the dashboard."""

from decimal import Decimal, InvalidOperation

from django.db import transaction

from annotation.core.errors import ClipwiseError
from annotation.labeling.aggregation import project_aggregation_apply
from annotation.models import AggregationMethod, Project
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
            project_aggregation_apply(project=project)
            transaction.on_commit(lambda: quality_refresh_soon(project_id=project.pk))
    return project
