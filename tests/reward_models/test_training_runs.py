"""Training runs through the real train worker: start, progress, evaluation, bundle, cancel, one at a time."""

import hashlib
import io
import re
import threading
import zipfile

import numpy as np
import pytest
from django.core.files.storage import default_storage
from django.db import connection

from annotation.core.errors import ClipwiseError, Conflict
from annotation.media.trajectories import trajectory_rollout
from reward_models.models import RewardModelRun
from reward_models.services.bundles import bundle_archive_name, bundle_staged
from reward_models.services.runs import run_cancel, run_start

from factories import make_oracle_preferences, make_project, wait_until

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.worker, pytest.mark.slow]


@pytest.fixture
def project():
    project = make_project(name="Training project")
    for seed in range(2):
        trajectory_rollout(project=project, policy="random", steps=150, seed=seed)
        trajectory_rollout(project=project, policy="gait", steps=150, seed=seed)
    make_oracle_preferences(project, 120)
    return project


def _finished(run):
    run.refresh_from_db()
    return run.finished


def test_a_run_trains_evaluates_and_exports_a_bundle(celery_worker, project):
    run = run_start(project=project, ensemble_size=2, hyperparameters={"max_epochs": 40, "patience": 8, "seed": 1})
    wait_until(lambda: _finished(run), timeout=300, what="the run to finish")
    assert run.status == RewardModelRun.Status.SUCCEEDED, run.error
    selection = [h for h in run.history if h.get("phase") != "refit"]
    assert 1 <= run.epoch <= 40 and len(selection) == run.epoch
    # then refit on every pair for the epochs the selection chose (at most the epochs it ran)
    assert 1 <= run.metrics["train/refit_epochs"] <= run.epoch
    assert len(run.history) == run.epoch + run.metrics["train/refit_epochs"]
    assert {"train/loss", "val/accuracy"} <= set(run.history[0])
    assert run.metrics["eval/accuracy"] > 0.75 and run.usable
    assert run.metrics["eval/return_pearson"] > 0.5  # the trajectories carry true rewards
    import torch

    # CLIPWISE_TRAIN_DEVICE=auto: CUDA on a host that has it, the CPU here; the run says which.
    assert run.metrics["train/device"] == ("cuda" if torch.cuda.is_available() else "cpu")
    assert len(run.traces) == 20 and all(len(t["rewards"]) == 30 for t in run.traces)
    from reward_models.ml.bundle import load_bundle

    # Where downloads look (in storage): bundles/run-<id>-<random>/ and its zip beside it, files under run-<id>/.
    assert re.fullmatch(rf"bundles/run-{run.pk}-[0-9a-f]{{8}}", run.bundle_path)
    assert run.bundle_archive == run.bundle_path + ".zip" and bundle_archive_name(run) == run.bundle_archive
    assert default_storage.size(run.bundle_archive) > 1000
    with default_storage.open(run.bundle_archive, "rb") as fh:
        data = fh.read()
    assert hashlib.sha256(data).hexdigest() == run.bundle_sha256
    with bundle_staged(run) as directory:
        names = {p.name for p in directory.iterdir()}
        assert {"model.safetensors", "config.json", "reward.onnx", "README.md"} <= names
        bundle = load_bundle(directory)
    obs = np.zeros((4, 17), np.float32)
    assert bundle.reward(obs, np.zeros((4, 6), np.float32)).shape == (4,)
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        assert {f"run-{run.pk}/{name}" for name in names} == set(zf.namelist())


def test_cancel_stops_a_running_run(celery_worker, project):
    run = run_start(project=project, ensemble_size=3, hyperparameters={"max_epochs": 5000, "patience": 5000})
    wait_until(lambda: RewardModelRun.objects.get(pk=run.pk).epoch >= 2, timeout=120, what="two epochs")
    run_cancel(run=run)
    wait_until(lambda: _finished(run), timeout=60, what="the run to stop")
    assert run.status == RewardModelRun.Status.CANCELLED
    assert run.epoch < 5000 and not run.bundle_path


def test_one_run_per_project_at_a_time_even_when_two_start_at_once(project):
    results: list[object] = []
    barrier = threading.Barrier(2)

    def start():
        barrier.wait()
        try:
            results.append(run_start(project=project))
        except Conflict as exc:
            results.append(exc)
        finally:
            connection.close()

    threads = [threading.Thread(target=start) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    runs = [r for r in results if isinstance(r, RewardModelRun)]
    refusals = [r for r in results if isinstance(r, Conflict)]
    assert len(runs) == 1 and len(refusals) == 1
    assert "wait for it to finish or cancel it" in refusals[0].message
    assert RewardModelRun.objects.filter(project=project).count() == 1
    run_cancel(run=runs[0])
    assert RewardModelRun.objects.get().status == RewardModelRun.Status.CANCELLED


def test_bad_requests_say_what_is_wrong(project):
    with pytest.raises(ClipwiseError, match="unknown hyperparameter 'momentum'"):
        run_start(project=project, hyperparameters={"momentum": 0.9})
    with pytest.raises(ClipwiseError, match="hyperparameter refit must be a boolean"):
        run_start(project=project, hyperparameters={"refit": "sometimes"})
    # Out-of-range values are refused here, with the range, not later in the worker.
    for key, value, bound in (("noise", 1.0, "at least 0 and below 1"), ("lr", 0, "above 0 and at most 1"),
                              ("patience", 0, "at least 1"), ("val_fraction", 1.2, "at least 0 and below 1"),
                              ("weight_decay", -1e-4, "at least 0"), ("max_epochs", 0, "between 1 and 10000")):  # fmt: skip
        with pytest.raises(ClipwiseError, match=f"hyperparameter {key} must be {bound}"):
            run_start(project=project, hyperparameters={key: value})
    with pytest.raises(ClipwiseError, match="No weights file"):
        run_start(project=project, architecture="resnet18", pretrained_weights="/nonexistent/resnet18.pth")
    empty = make_project(name="No labels")
    with pytest.raises(ClipwiseError, match="0 usable preferences"):
        run_start(project=empty)
    assert not RewardModelRun.objects.exists()
    off = run_start(project=project, hyperparameters={"refit": "false"})  # as a form or JSON sends it
    assert off.hyperparameters == {"refit": False}
