"""A project's History page: every audited change to it and its rows, newest first, with old and new values."""

from dataclasses import dataclass

from auditlog.models import LogEntry
from django.core.paginator import Page, Paginator

from annotation.access.audit import MASKED
from annotation.models import Project

#: Entries per page.
PAGE_SIZE = 50
#: The verb shown for each audit action.
ACTIONS = {
    LogEntry.Action.CREATE: "created",
    LogEntry.Action.UPDATE: "changed",
    LogEntry.Action.DELETE: "deleted",
    LogEntry.Action.ACCESS: "opened",
}


@dataclass(frozen=True)
class Change:
    """One field of an entry: its label, the value before and after (as the log stored them)."""

    field: str
    old: str
    new: str


def _value(value) -> str:
    text = "—" if value in (None, "", "None") else str(value)
    return "(secret)" if text == MASKED else text


def _reverse_relations(entry: LogEntry) -> set[str]:
    """Labels of the model's reverse relations, which django-auditlog lists (with no value) when a row is created."""
    model = entry.content_type.model_class()
    if model is None:
        return set()
    return {
        str(getattr(f, "verbose_name", None) or f.name).replace("_", " ")
        for f in model._meta.get_fields()
        if f.auto_created and not f.concrete
    } | {f.name for f in model._meta.get_fields() if f.auto_created and not f.concrete}


def _changes(entry: LogEntry) -> list[Change]:
    """The entry's fields as (label, old, new); a new row shows its values only, m2m what was added or removed."""
    rows = []
    created = entry.action == LogEntry.Action.CREATE
    skip = _reverse_relations(entry) if created else set()
    for field, values in (entry.changes_display_dict or {}).items():
        if field in skip:
            continue
        if isinstance(values, dict):  # many-to-many: {"type": "m2m", "operation": "add", "objects": [...]}
            verb = values.get("operation", "change")
            rows.append(Change(field=field, old="", new=f"{verb}: {', '.join(map(str, values.get('objects', [])))}"))
            continue
        old, new = (list(values) + ["", ""])[:2]
        if created:
            if _value(new) != "—":
                rows.append(Change(field=field, old="", new=_value(new)))
            continue
        rows.append(Change(field=field, old=_value(old), new=_value(new)))
    return rows


def project_history(*, project: Project, page: str | int | None) -> tuple[Page, list[dict]]:
    """One page of the project's audit entries (django-auditlog, stored with the project's id), newest first."""
    entries = (
        LogEntry.objects.filter(additional_data__project_id=project.pk)
        .select_related("actor", "content_type")
        .order_by("-timestamp", "-id")
    )
    shown = Paginator(entries, PAGE_SIZE).get_page(page)
    rows = [
        {
            "entry": entry,
            "what": f"{entry.content_type.name} · {entry.object_repr}",
            "action": ACTIONS.get(entry.action, str(entry.action)),
            "who": entry.actor.get_username() if entry.actor else "system (a command or the shell)",
            "changes": _changes(entry),
        }
        for entry in shown
    ]
    return shown, rows
