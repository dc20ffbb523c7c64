"""The admin's share of tenancy: a non-superuser sees and changes only rows of the projects they manage.

Every ModelAdmin of a project's rows (annotation, qualification, reward_models) derives from
ProjectScopedAdmin and names the path from its model to the project. A row of another project
is missing from the lists, filters and choices, and its change page answers as for an id that
does not exist (the admin's "doesn't exist" redirect), so ids reveal nothing.
"""

from django.contrib import admin

from annotation.access.tenancy import PM, projects_of, scope_to_projects
from annotation.models import Project


class ProjectScopedAdmin(admin.ModelAdmin):
    """A ModelAdmin whose rows, project filters and project choices are the caller's managed projects."""

    #: The lookup from this admin's model to its Project ("pk" for the Project admin itself).
    project_field = "project"

    def get_queryset(self, request):
        return scope_to_projects(
            super().get_queryset(request), user=request.user, roles=(PM,), field=self.project_field
        )

    def get_list_filter(self, request):
        # A plain project filter would list every project's name; this one lists the projects of the rows shown.
        return [
            (f, admin.RelatedOnlyFieldListFilter) if isinstance(f, str) and f.split("__")[-1] == "project" else f
            for f in super().get_list_filter(request)
        ]

    def formfield_for_foreignkey(self, db_field, request, **kwargs):
        if db_field.related_model is Project:
            kwargs["queryset"] = projects_of(user=request.user, roles=(PM,))
        return super().formfield_for_foreignkey(db_field, request, **kwargs)

    def formfield_for_manytomany(self, db_field, request, **kwargs):
        if db_field.related_model is Project:
            kwargs["queryset"] = projects_of(user=request.user, roles=(PM,))
        return super().formfield_for_manytomany(db_field, request, **kwargs)
