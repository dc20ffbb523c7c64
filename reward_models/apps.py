"""App configuration for reward_models."""

from django.apps import AppConfig


class RewardModelsConfig(AppConfig):
    """Training runs and bundles."""

    default_auto_field = "django.db.models.BigAutoField"
    name = "reward_models"
