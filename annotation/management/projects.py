"""What the management commands share: finding the project a command names."""

from django.core.management.base import CommandError

from annotation.models import Project


def project_from_ref(ref: str) -> Project:
    """The project with this id or exact name, or a CommandError that lists the existing ones."""
    project = Project.objects.filter(pk=int(ref)).first() if ref.isdigit() else Project.objects.filter(name=ref).first()
    if project is None:
        raise CommandError(
            f"No project {ref!r}. Existing: {', '.join(Project.objects.values_list('name', flat=True)) or 'none'}."
        )
    return project
