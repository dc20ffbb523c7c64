"""App configuration for annotation."""

from django.apps import AppConfig
from django.db.models.signals import post_migrate


class AnnotationConfig(AppConfig):
    """Projects, trajectories, segments, clips, pairs, judgements."""

    default_auto_field = "django.db.models.BigAutoField"
    name = "annotation"

    def ready(self) -> None:
        from annotation.auth_backends import connect_signals
        from annotation.roles import roles_ensure

        connect_signals()

        post_migrate.connect(roles_ensure, dispatch_uid="clipwise-roles")
