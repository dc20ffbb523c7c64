"""Retraining beat: projects with retrain_every new preferences since their last run get a run like their last.

A last run that went on from another with every layer training (``head_only`` false: continual
training) is followed by one that goes on from it; a head-only fine-tune is followed by a fresh
run with its settings, as before.
"""

import logging

from annotation.core.errors import ClipwiseError
from annotation.models import Project
from reward_models.models import RewardModelRun
from reward_models.selectors import training_preferences
from reward_models.services.runs import run_start

logger = logging.getLogger(__name__)


def projects_due_for_retraining() -> list[tuple[Project, RewardModelRun]]:
    """(project, its last successful run) of projects with retrain_every new preferences since their last run.

    "Since their last run" counts from the newest run of any outcome, so a run that failed
    is not retried until as many new preferences again have arrived. Projects whose model
    was never trained by hand are left alone (there are no settings to copy).
    """
    due = []
    for project in Project.objects.filter(status=Project.Status.ACTIVE, retrain_every__gt=0):
        runs = RewardModelRun.objects.filter(project=project)
        if runs.filter(status__in=RewardModelRun.ACTIVE_STATUSES).exists():
            continue
        template = runs.filter(status=RewardModelRun.Status.SUCCEEDED).order_by("-finished_at", "-pk").first()
        if template is None:
            continue
        latest = runs.order_by("-created_at", "-pk").first()
        labels = training_preferences(project=project, label_filter=template.label_filter, voters=template.voters)
        usable = sum(1 for *_, mu in labels if mu is not None)
        if usable - latest.n_preferences >= project.retrain_every:
            due.append((project, template))
    return due


def _continues(run: RewardModelRun) -> bool:
    """Whether the run trained every layer on from another: its successor then goes on from it, as it did."""
    return run.init_from_id is not None and run.hyperparameters.get("head_only") is False


def retrain_due_projects() -> int:
    """Start a run like the last successful one for every project that is due; returns how many started."""
    started = 0
    for project, last in projects_due_for_retraining():
        go_on = _continues(last)
        hyperparameters = {k: v for k, v in last.hyperparameters.items() if go_on or k != "head_only"}
        try:
            run_start(
                project=project, architecture=last.architecture, ensemble_size=last.ensemble_size,
                hyperparameters=hyperparameters, label_filter=last.label_filter, voters=last.voters, encoder_mode=last.encoder_mode,
                pretrained_weights=last.pretrained_weights, base_run=last.base_run,
                init_from=last if go_on else None,
            )  # fmt: skip
            started += 1
            logger.info("retraining %s like run %s", project, last.pk)
        except ClipwiseError as exc:
            logger.info("not retraining %s: %s", project, exc.message)
    return started
