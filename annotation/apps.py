"""App configuration for annotation."""

from auditlog.signals import pre_log
from django.apps import AppConfig
from django.db.models.signals import post_migrate


class AnnotationConfig(AppConfig):
    """Projects, trajectories, segments, clips, pairs, judgements."""

    default_auto_field = "django.db.models.BigAutoField"
    name = "annotation"

    def ready(self) -> None:
        # Inside ready(): these modules import models, which the app registry loads first.
        from annotation.access.audit import audit_actor_connect, audit_pre_log
        from annotation.access.auth_backends import connect_signals
        from annotation.access.roles import roles_ensure
        from annotation.core.signals import pair_aggregated
        from annotation.datasets.selectors import builtin_quality_metrics_register
        from annotation.quality.snapshot import pair_aggregated_receiver

        connect_signals()
        builtin_quality_metrics_register()  # before other apps' ready() adds theirs: a stable order
        pair_aggregated.connect(pair_aggregated_receiver, dispatch_uid="clipwise-quality-refresh")

        post_migrate.connect(roles_ensure, dispatch_uid="clipwise-roles")
        pre_log.connect(audit_pre_log, dispatch_uid="clipwise-audit-pre-log")
        audit_actor_connect()
