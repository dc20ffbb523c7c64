"""App configuration for frontend."""

from django.apps import AppConfig


class FrontendConfig(AppConfig):
    """Templates, static files and page views."""

    default_auto_field = "django.db.models.BigAutoField"
    name = "frontend"
