"""App configuration for qualification."""

from django.apps import AppConfig


class QualificationConfig(AppConfig):
    """Gold pairs, qualification attempts and honeypots."""

    default_auto_field = "django.db.models.BigAutoField"
    name = "qualification"

    def ready(self) -> None:
        from annotation.core.signals import honeypot_judged
        from qualification.honeypots import honeypot_answer_record

        honeypot_judged.connect(honeypot_answer_record, dispatch_uid="clipwise-honeypot-answer")

        from qualification.quality_metrics import register as register_quality_metrics

        register_quality_metrics()
