"""App configuration for qualification."""

from django.apps import AppConfig


class QualificationConfig(AppConfig):
    """Gold pairs and qualification attempts."""

    default_auto_field = "django.db.models.BigAutoField"
    name = "qualification"
