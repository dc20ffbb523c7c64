"""Tenancy for old deployments: every project manager and ML engineer joins every existing project.

Before roles per project, every PM and ML engineer saw every project. So that nobody loses a
project on upgrade, each user in the "project manager" group (or staff) becomes PM, and each
user in the "ML engineer" group ML engineer, of every project that exists now. A user already
on a project (as an annotator) keeps that membership. Projects made afterwards have only the
people their PM adds (docs/adr/0031-project-tenancy.md); reversing removes nothing.
"""

from django.db import migrations
from django.db.models import Q

PROJECT_MANAGER = "project manager"
ML_ENGINEER = "ML engineer"


def staff_join_projects(apps, schema_editor):
    User = apps.get_model("auth", "User")
    Project = apps.get_model("annotation", "Project")
    Membership = apps.get_model("annotation", "Membership")
    pms = set(
        User.objects.filter(Q(groups__name=PROJECT_MANAGER) | Q(is_staff=True), is_superuser=False).values_list(
            "pk", flat=True
        )
    )
    mls = set(User.objects.filter(groups__name=ML_ENGINEER, is_superuser=False).values_list("pk", flat=True)) - pms
    roles = {**dict.fromkeys(mls, "ml_engineer"), **dict.fromkeys(pms, "pm")}
    if not roles:
        return
    taken = set(Membership.objects.values_list("project_id", "user_id"))
    Membership.objects.bulk_create(
        [
            Membership(project_id=project_id, user_id=user_id, role=role)
            for project_id in Project.objects.values_list("pk", flat=True)
            for user_id, role in roles.items()
            if (project_id, user_id) not in taken
        ],
        batch_size=1000,
    )


class Migration(migrations.Migration):
    dependencies = [
        ("annotation", "0014_project_roles_and_token_projects"),
        ("auth", "0012_alter_user_first_name_max_length"),
    ]

    operations = [migrations.RunPython(staff_join_projects, migrations.RunPython.noop)]
