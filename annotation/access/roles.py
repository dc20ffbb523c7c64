"""The three roles as Django groups, kept in step with the models after every migrate.

Only superusers manage users, groups and permissions: no role holds a permission of the
``auth`` app, and one granted by hand to a role's group is taken back on the next migrate
(a PM who could change users could make themselves superuser or set others' passwords).
"""

from django.contrib.auth.models import Group, Permission

ANNOTATOR = "annotator"
PROJECT_MANAGER = "project manager"
ML_ENGINEER = "ML engineer"
#: Scripted annotators (reward_models.services.synthetic): exempt from the watching and speed rules,
#: which check human attention, not a script's.
SYNTHETIC_ANNOTATOR = "synthetic annotator"

#: Apps whose every model a project manager may manage in the admin.
PM_APPS = ("annotation", "qualification", "reward_models")
#: What an ML engineer may read (and, for trajectories and runs, write) in the admin.
ML_PERMS = (
    ("annotation", "view_project"),
    ("annotation", "add_trajectory"),
    ("annotation", "view_trajectory"),
    ("annotation", "view_segment"),
    ("annotation", "view_clip"),
)


def roles_ensure(**_kwargs) -> None:
    """Create the role groups and give them their permissions; safe to run repeatedly."""
    Group.objects.get_or_create(name=ANNOTATOR)
    pm, _ = Group.objects.get_or_create(name=PROJECT_MANAGER)
    pm_perms = Permission.objects.filter(content_type__app_label__in=PM_APPS)
    pm.permissions.add(*pm_perms)
    ml, _ = Group.objects.get_or_create(name=ML_ENGINEER)
    for app, codename in ML_PERMS:
        perm = Permission.objects.filter(content_type__app_label=app, codename=codename).first()
        if perm:
            ml.permissions.add(perm)
    auth_perms = Permission.objects.filter(content_type__app_label="auth")
    for group in Group.objects.filter(name__in=(ANNOTATOR, PROJECT_MANAGER, ML_ENGINEER)):
        group.permissions.remove(*auth_perms)


def user_has_role(user, role: str) -> bool:
    """Whether the user is in the role's group (superusers count as project managers)."""
    if not getattr(user, "is_authenticated", False):
        return False
    if role == PROJECT_MANAGER and user.is_superuser:
        return True
    return user.groups.filter(name=role).exists()


def user_is_synthetic(user_id: int) -> bool:
    """Whether the account is a synthetic (scripted) annotator."""
    return Group.objects.filter(name=SYNTHETIC_ANNOTATOR, user__id=user_id).exists()
