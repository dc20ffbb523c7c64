"""The reward-model pages: a PM starts, watches, cancels and downloads runs and starts synthetic annotators; others are refused."""

import io
import re
import zipfile

import numpy as np
import pytest
import requests
from django.db import transaction
from django.test import Client
from quality_fixtures import build_quality_project

from annotation.access.roles import ANNOTATOR, PROJECT_MANAGER
from annotation.labeling.pairs import pairs_sample
from annotation.media.trajectories import trajectory_rollout
from annotation.models import Membership, Project
from annotation.quality.figures import project_quality_compute
from reward_models.models import RewardModelRun, SyntheticAnnotator

from factories import (
    make_oracle_preferences,
    make_project,
    make_qualified,
    make_user,
    mark_clips_ready,
    quality_computed,
    wait_until,
)


def _project(n_preferences: int = 100) -> Project:
    project = make_project(name="Pages")
    with transaction.atomic():  # ready before the worker hears of the clips: it renders nothing
        trajs = [
            trajectory_rollout(project=project, policy=policy, steps=150, seed=seed)
            for policy in ("random", "gait")
            for seed in range(2)
        ]
        mark_clips_ready(trajs)
    make_oracle_preferences(project, n_preferences)
    return project


def _pm() -> Client:
    client = Client()
    client.force_login(make_user("pm", role=PROJECT_MANAGER))  # a PM by group, not staff
    return client


def _messages(response) -> str:
    return " ".join(str(m) for m in response.context["messages"]) if response.context else ""


@pytest.mark.django_db(transaction=True)
@pytest.mark.worker
@pytest.mark.slow
def test_a_pm_starts_watches_and_downloads_a_run(celery_worker):
    project = _project()
    pm = _pm()
    page = pm.get(f"/projects/{project.pk}/runs/")
    assert page.status_code == 200
    html = page.content.decode()
    assert "Start a training run" in html and "No runs yet" in html and "100</strong> usable preferences" in html

    response = pm.post(
        f"/projects/{project.pk}/runs/",
        {"architecture": "mlp", "ensemble_size": "2", "label_filter": "majority", "lr": "", "max_epochs": "30",
         "patience": "6", "seed": "4", "encoder_mode": "frozen", "pretrained_weights": "", "base_run": "", "init_from": ""},
    )  # fmt: skip
    run = RewardModelRun.objects.get(project=project)
    assert response.status_code == 302 and response["Location"] == f"/runs/{run.pk}/"
    assert run.hyperparameters == {"max_epochs": 30, "patience": 6, "seed": 4} and run.ensemble_size == 2
    assert run.created_by.username == "pm"

    watching = pm.get(f"/runs/{run.pk}/").content.decode()
    assert '<meta http-equiv="refresh"' in watching  # the page follows the run until it is done
    assert "Cancel run" in watching

    def finished():
        run.refresh_from_db()
        return run.finished

    wait_until(finished, timeout=300, what="the run to finish")
    assert run.status == "succeeded", run.error
    done = pm.get(f"/runs/{run.pk}/").content.decode()
    assert '<meta http-equiv="refresh"' not in done and "Cancel run" not in done
    for chart in ("loss", "accuracy", "traces"):
        svg = re.search(rf'data-chart="{chart}".*?<svg(.*?)</svg>', done, re.S)
        assert svg, chart
        assert svg.group(1).count('class="series"') >= 2, chart  # lines drawn, not an empty frame
    assert f"{run.metrics['eval/accuracy']:.3f}" in done
    assert "Usable" in done and "Download bundle" in done

    names = set(zipfile.ZipFile(io.BytesIO(_download(pm, f"/runs/{run.pk}/bundle.zip"))).namelist())
    assert {f"run-{run.pk}/{f}" for f in ("model.safetensors", "config.json", "reward.onnx", "README.md")} <= names

    listing = pm.get(f"/projects/{project.pk}/runs/").content.decode()
    assert f"/runs/{run.pk}/bundle.zip" in listing and "usable</span>" in listing
    status = pm.get(f"/projects/{project.pk}/runs/status.json").json()
    assert status["runs"][0] == {
        "id": run.pk, "status": "succeeded", "status_display": "Succeeded", "phase": "succeeded", "epoch": run.epoch,
        "max_epochs": 30,
        "percent": 100, "progress": f"Epoch {run.epoch} of at most 30.", "finished": True,
        "accuracy": run.metrics["eval/accuracy"], "usable": True,
    }  # fmt: skip
    # a small project: after early stopping the exported model was refit on every pair
    refit = [h for h in run.history if h.get("phase") == "refit"]
    assert refit and run.metrics["train/refit_epochs"] == len(refit) == refit[-1]["refit/epochs"]
    assert len(run.history) == run.epoch + len(refit)  # run.epoch counts the selection pass
    assert f"refit {len(refit)} on all pairs" in done and "then the model was refit on all of them" in done
    held_out = run.metrics["data/val_pairs"]
    assert 0 < held_out < run.n_preferences and f"pairs; {held_out} held out to pick the epochs" in done
    card = zipfile.ZipFile(io.BytesIO(_download(pm, f"/runs/{run.pk}/bundle.zip")))
    readme = card.read(f"run-{run.pk}/README.md").decode()
    assert f"for the {len(refit)} epochs that pass chose" in readme


def _download(client, url: str) -> bytes:
    """A download's bytes, sent as an attachment: by Django, or by the object store behind a presigned redirect."""
    response = client.get(url)
    if response.status_code == 302:  # media on an object store (tests/distributed.py): a presigned URL for the PM
        got = requests.get(response["Location"], timeout=60)
        assert got.status_code == 200 and got.headers["Content-Disposition"].startswith("attachment")
        return got.content
    assert response.status_code == 200 and response["Content-Disposition"].startswith("attachment")
    return b"".join(response.streaming_content)


@pytest.mark.django_db(transaction=True)
@pytest.mark.worker
@pytest.mark.slow
def test_a_pm_cancels_a_running_run_from_its_page(celery_worker):
    project = _project()
    pm = _pm()
    pm.post(f"/projects/{project.pk}/runs/", {"architecture": "mlp", "max_epochs": "5000", "patience": "5000"})
    run = RewardModelRun.objects.get(project=project)
    wait_until(lambda: RewardModelRun.objects.get(pk=run.pk).epoch >= 1, timeout=120, what="an epoch")
    page = pm.get(f"/runs/{run.pk}/").content.decode()
    assert re.search(r"Epoch \d+ of at most 5000", page) and "s per epoch" in page
    again = pm.post(f"/projects/{project.pk}/runs/", {"architecture": "mlp"}, follow=True)
    assert "still running; wait for it to finish or cancel it" in _messages(again)
    response = pm.post(f"/runs/{run.pk}/cancel", follow=True)
    assert "will stop at the end of its current epoch" in _messages(response)
    wait_until(lambda: RewardModelRun.objects.get(pk=run.pk).status == "cancelled", timeout=60, what="the run to stop")
    page = pm.get(f"/runs/{run.pk}/").content.decode()
    assert "Cancelled after" in page and "Download bundle" not in page
    assert pm.get(f"/runs/{run.pk}/bundle.zip").status_code == 404
    late = pm.post(f"/runs/{run.pk}/cancel", follow=True)
    assert "there is nothing to cancel" in _messages(late)


@pytest.mark.django_db
def test_refusals_on_the_start_form_are_shown_to_the_pm():
    project = _project(n_preferences=4)
    pm = _pm()
    response = pm.post(f"/projects/{project.pk}/runs/", {"architecture": "mlp"}, follow=True)
    assert "4 usable preferences" in _messages(response) and "at least 10" in _messages(response)
    response = pm.post(f"/projects/{project.pk}/runs/", {"architecture": "mlp", "ensemble_size": "many"}, follow=True)
    assert "Ensemble members must be a whole number" in _messages(response)
    response = pm.post(
        f"/projects/{project.pk}/runs/", {"architecture": "resnet18", "pretrained_weights": "/no/such.pth"}, follow=True
    )
    assert "No weights file at /no/such.pth" in _messages(response)
    response = pm.post(f"/projects/{project.pk}/runs/", {"architecture": "mlp", "noise": "1.5"}, follow=True)
    assert "hyperparameter noise must be at least 0 and below 1" in _messages(response) and "got 1.5" in _messages(
        response
    )
    assert not RewardModelRun.objects.exists()


@pytest.mark.django_db
def test_a_pm_trains_on_from_a_finished_run_with_every_layer():
    project = _project(n_preferences=12)
    pm = _pm()
    refused = pm.post(f"/projects/{project.pk}/runs/", {"architecture": "mlp", "head_only": "false"}, follow=True)
    assert "Choose the run to start from, or leave head_only out" in _messages(refused)
    start = RewardModelRun.objects.create(project=project, status="succeeded", bundle_path="bundles/x", ensemble_size=2)
    form = pm.get(f"/projects/{project.pk}/runs/").content.decode()
    assert "every layer (continual training" in form and f'<option value="{start.pk}">run {start.pk}' in form
    response = pm.post(
        f"/projects/{project.pk}/runs/", {"architecture": "mlp", "init_from": str(start.pk), "head_only": "false"}
    )
    run = RewardModelRun.objects.exclude(pk=start.pk).get(project=project)
    assert response.status_code == 302 and run.init_from == start and run.hyperparameters == {"head_only": False}
    assert run.ensemble_size == 2 and run.max_epochs == 20
    assert f"trained on from run {start.pk}" in pm.get(f"/projects/{project.pk}/runs/").content.decode()
    page = pm.get(f"/runs/{run.pk}/").content.decode()
    assert "every layer trained on from" in page and "head fine-tuned" not in page


@pytest.mark.django_db
def test_the_start_form_suggests_a_noise_setting_from_the_labels_and_the_run_keeps_it():
    """Annotators right 85% of the time: the form says how often the labels are wrong and what noise matches."""
    qp = build_quality_project(seed=2, n_pairs=60, accuracies=(0.85, 0.85, 0.85, 0.85))
    pm = Client()
    pm.force_login(qp.pm)
    html = pm.get(f"/projects/{qp.project.pk}/runs/").content.decode()
    assert "Dawid-Skene puts" not in html  # no snapshot yet: the page computes none; the worker does
    quality_computed(qp.project)
    html = pm.get(f"/projects/{qp.project.pk}/runs/").content.decode()
    estimate = project_quality_compute(project=qp.project)["methods"]["label_error"]
    assert estimate["suggested_noise"] is not None and estimate["error"] > 0
    shown = f"Dawid-Skene puts {100 * estimate['error']:.1f}% of this project's labels wrong; "
    assert shown + f"{estimate['suggested_noise']} matches that" in html
    response = pm.post(
        f"/projects/{qp.project.pk}/runs/", {"architecture": "mlp", "noise": str(estimate["suggested_noise"])}
    )
    run = RewardModelRun.objects.get(project=qp.project)
    assert response.status_code == 302 and run.hyperparameters["noise"] == estimate["suggested_noise"]
    # A project without repeated answers gets the plain explanation instead of a number.
    plain_project = _project(n_preferences=12)
    quality_computed(plain_project)
    plain = pm.get(f"/projects/{plain_project.pk}/runs/").content.decode()
    assert "Dawid-Skene puts" not in plain and "share of answers the model takes as random" in plain


@pytest.mark.django_db
def test_a_pm_starts_synthetic_annotators_from_the_runs_page():
    project = _project(n_preferences=0)
    pairs_sample(project=project, n=30, rng=np.random.default_rng(0))
    pm = _pm()
    response = pm.post(
        f"/projects/{project.pk}/runs/synthetic",
        {"teacher": "mistake", "param": "0.3", "n_labels": "25", "count": "2", "seed": "5"},
        follow=True,
    )
    assert "25 labels each are queued" in _messages(response)
    made = list(SyntheticAnnotator.objects.order_by("pk"))
    assert [(s.teacher, s.params, s.seed, s.labels_requested) for s in made] == [
        ("mistake", {"eps": 0.3}, 5, 25),
        ("mistake", {"eps": 0.3}, 6, 25),
    ]
    assert all(Membership.objects.get(user=s.user, project=project).qualified_at for s in made)
    html = pm.get(f"/projects/{project.pk}/runs/").content.decode()
    assert html.count("data-synthetic=") == 2 and "mistake (eps 0.3)" in html and "0 of 25" in html
    status = pm.get(f"/projects/{project.pk}/runs/status.json").json()
    assert [s["labels_requested"] for s in status["synthetic"]] == [25, 25] and all(
        s["busy"] for s in status["synthetic"]
    )

    more = pm.post(f"/projects/{project.pk}/runs/synthetic", {"synthetic": made[0].pk, "n_labels": "10"}, follow=True)
    assert "10 labels each are queued" in _messages(more)
    made[0].refresh_from_db()
    assert made[0].labels_requested == 35

    bad = pm.post(
        f"/projects/{project.pk}/runs/synthetic", {"teacher": "mistake", "param": "2", "n_labels": "5"}, follow=True
    )
    assert "eps of the mistake teacher must be at least 0 and at most 1" in _messages(bad)
    none = pm.post(
        f"/projects/{project.pk}/runs/synthetic", {"teacher": "oracle", "param": "1", "n_labels": "5"}, follow=True
    )
    assert "takes no parameter" in _messages(none)
    assert SyntheticAnnotator.objects.count() == 2


@pytest.mark.django_db
def test_annotators_and_visitors_are_kept_out():
    project = _project(n_preferences=12)
    run = RewardModelRun.objects.create(
        project=project, status="succeeded", bundle_path="bundles/x", bundle_archive="bundles/x.zip"
    )
    annotator = make_user("ann", role=ANNOTATOR)
    make_qualified(annotator, project)
    client = Client()
    client.force_login(annotator)
    gets = [
        f"/projects/{project.pk}/runs/",
        f"/projects/{project.pk}/runs/status.json",
        f"/runs/{run.pk}/",
        f"/runs/{run.pk}/bundle.zip",
    ]
    posts = [f"/projects/{project.pk}/runs/", f"/projects/{project.pk}/runs/synthetic", f"/runs/{run.pk}/cancel"]
    for url in gets:
        assert client.get(url).status_code == 403, url
    for url in posts:
        assert client.post(url, {"architecture": "mlp", "teacher": "oracle", "n_labels": "5"}).status_code == 403, url
    assert RewardModelRun.objects.count() == 1 and not SyntheticAnnotator.objects.exists()
    visitor = Client()
    for url in gets:
        response = visitor.get(url)
        assert response.status_code == 302 and response["Location"].startswith("/accounts/login/"), url
    # The project page and the dashboard link to the reward models for PMs.
    staff = make_user("boss", is_staff=True)
    client.force_login(staff)
    assert f'href="/projects/{project.pk}/runs/"' in client.get(f"/projects/{project.pk}/").content.decode()


@pytest.mark.django_db
def test_the_admin_lists_runs_and_asks_synthetic_annotators_for_more():
    project = _project(n_preferences=12)
    pairs_sample(project=project, n=5, rng=np.random.default_rng(0))
    run = RewardModelRun.objects.create(project=project, status="succeeded", bundle_path="bundles/x")
    admin = make_user("root", is_staff=True, is_superuser=True)
    client = Client()
    client.force_login(admin)
    listing = client.get("/admin/reward_models/rewardmodelrun/")
    assert listing.status_code == 200 and f'href="/runs/{run.pk}/"' in listing.content.decode()
    assert client.get("/admin/reward_models/rewardmodelrun/add/").status_code == 200
    assert client.get(f"/admin/reward_models/rewardmodelrun/{run.pk}/change/").status_code == 200
    from reward_models.services.synthetic import synthetic_annotator_create

    synthetic = synthetic_annotator_create(project=project, teacher="oracle")
    assert client.get("/admin/reward_models/syntheticannotator/add/").status_code == 403  # made by the service
    response = client.post(
        "/admin/reward_models/syntheticannotator/",
        {"action": "label_more", "_selected_action": [synthetic.pk]},
        follow=True,
    )
    assert "100 more labels queued" in _messages(response)
    synthetic.refresh_from_db()
    assert synthetic.labels_requested == 100
