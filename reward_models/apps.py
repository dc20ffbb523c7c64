"""App configuration for reward_models."""

from django.apps import AppConfig


class RewardModelsConfig(AppConfig):
    """Training runs and bundles."""

    default_auto_field = "django.db.models.BigAutoField"
    name = "reward_models"
    verbose_name = "Reward models"

    def ready(self) -> None:
        # Inside ready(): models may be imported only once the app registry is loaded.
        from annotation.datasets.filters import synthetic_accounts_register
        from reward_models.models import SyntheticAnnotator

        # Datasets and exports can then keep or drop the pairs its accounts voted on (voters filter).
        synthetic_accounts_register(fn=lambda: SyntheticAnnotator.objects.values("user_id"))
