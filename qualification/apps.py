"""App configuration for qualification."""

from django.apps import AppConfig


class QualificationConfig(AppConfig):
    """Gold pairs, qualification attempts and honeypots."""

    default_auto_field = "django.db.models.BigAutoField"
    name = "qualification"

    def ready(self) -> None:
        # Inside ready(): these modules import models, which the app registry loads first.
        from annotation.core.signals import honeypot_judged
        from qualification.honeypots import honeypot_answer_record
        from qualification.quality_metrics import register as register_quality_metrics

        honeypot_judged.connect(honeypot_answer_record, dispatch_uid="clipwise-honeypot-answer")
        register_quality_metrics()
