"""The broker unreachable: votes are saved; uploads, exports and runs are accepted and complete once it is back."""

import os
import signal
import threading
import time
import uuid

import numpy as np
import pytest
from django.core.files.uploadedfile import SimpleUploadedFile
from django.db import connections
from django.test import Client

from annotation.access.roles import ANNOTATOR, ML_ENGINEER, PROJECT_MANAGER
from annotation.access.tokens import token_create
from annotation.core import jobs
from annotation.labeling.pairs import pair_create, pairs_sample
from annotation.media.trajectories import trajectory_rollout
from annotation.models import Clip, DatasetExport, Judgement
from reward_models.models import RewardModelRun, SyntheticAnnotator
from reward_models.services.synthetic import NOT_QUEUED

from factories import (
    make_oracle_preferences,
    make_project,
    make_qualified,
    make_user,
    mark_clips_ready,
    npz_bytes,
    trajectory_arrays,
    wait_until,
)

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.worker, pytest.mark.slow]


def test_with_the_broker_down_work_is_accepted_and_done_once_it_is_back(own_redis, workers):
    workers.start()
    project = make_project(name="Broker outage")
    trajectories = [trajectory_rollout(project=project, policy=p, steps=150, seed=s) for p in ("random", "gait")
                    for s in range(2)]  # fmt: skip
    mark_clips_ready(trajectories)
    segments = list(trajectories[0].segments.order_by("start"))
    pair_create(project=project, segment_a=segments[0], segment_b=segments[1])  # open, for the annotator
    make_oracle_preferences(project, 60)
    annotator = make_user("ana", role=ANNOTATOR)
    make_qualified(annotator, project)
    labeler = Client()
    labeler.force_login(annotator)
    _, secret = token_create(user=make_user("mle", role=ML_ENGINEER), name="ci", can_read=True, can_write=True)
    api = Client(headers={"Authorization": f"Token {secret}"})

    own_redis.stop()  # the broker is gone, for the web and the worker alike

    lease = labeler.post(f"/api/v1/projects/{project.pk}/next-pair")
    assert lease.status_code == 200
    vote = labeler.post(
        "/api/v1/judgements",
        {"assignment": lease.json()["assignment"], "choice": "left", "client_id": str(uuid.uuid4())},
        content_type="application/json",
    )
    assert vote.status_code == 201 and Judgement.objects.filter(annotator=annotator).count() == 1
    upload = api.post(
        f"/api/v1/projects/{project.pk}/trajectories",
        {"file": SimpleUploadedFile("run.npz", npz_bytes(**trajectory_arrays(project.environment, 60, seed=9))),
         "source": "policy", "policy_name": "ppo"},
    )  # fmt: skip
    assert upload.status_code == 201, upload.content
    export = api.post(f"/api/v1/projects/{project.pk}/exports/start", {}, content_type="application/json")
    assert export.status_code == 202, export.content
    run = api.post(
        f"/api/v1/projects/{project.pk}/runs/start",
        {"ensemble_size": 1, "hyperparameters": {"max_epochs": 5}},
        content_type="application/json",
    )
    assert run.status_code == 202, run.content
    new_clips = Clip.objects.filter(segment__trajectory_id=upload.json()["id"])
    assert new_clips.count() == 2 and all(c.status == Clip.Status.PENDING for c in new_clips)

    own_redis.start()  # back, empty: every message sent while it was down is lost

    def all_done():
        return (
            all(c.status == Clip.Status.READY for c in new_clips.all())
            and DatasetExport.objects.get(pk=export.json()["id"]).status == DatasetExport.Status.READY
            and RewardModelRun.objects.get(pk=run.json()["id"]).finished
        )

    wait_until(all_done, timeout=120, what=lambda: f"the sweep to publish the waiting work again\n{workers.logs()}")
    assert RewardModelRun.objects.get(pk=run.json()["id"]).status == RewardModelRun.Status.SUCCEEDED


def _within(seconds: float, call):
    """call()'s answer and how long it took; fails the test when it does not answer within seconds."""
    answer: list = []
    started = time.monotonic()

    def run() -> None:
        try:
            answer.append(call())
        finally:
            connections.close_all()  # this thread's database connection

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(timeout=seconds)
    assert answer, f"no answer within {seconds:.0f} s: the request waits for the broker"
    return answer[0], time.monotonic() - started


def test_with_the_broker_frozen_uploads_exports_and_runs_answer_at_once_and_finish_after(own_redis, workers):
    """A broker that keeps its TCP connections open but never answers (a hung Redis, a dropped route).

    Publishing waits at most the transport's socket timeout (config.settings CELERY_BROKER_TRANSPORT_OPTIONS),
    never forever: the rows are saved and the request answers; once the broker answers again the sweep
    finds the waiting rows and the workers finish them.
    """
    workers.start()
    project = make_project(name="Broker frozen")
    trajectories = [trajectory_rollout(project=project, policy="random", steps=150, seed=s) for s in range(3)]
    mark_clips_ready(trajectories)
    make_oracle_preferences(project, 60)
    _, secret = token_create(user=make_user("mle", role=ML_ENGINEER), name="ci", can_read=True, can_write=True)
    api = Client(headers={"Authorization": f"Token {secret}"})
    pm = Client()
    pm.force_login(make_user("pm", role=PROJECT_MANAGER))
    assert api.get(f"/api/v1/projects/{project.pk}").status_code == 200  # views loaded before the clock runs

    os.kill(own_redis.proc.pid, signal.SIGSTOP)  # the broker's sockets stay open, and nothing answers
    try:
        upload, upload_s = _within(
            60,
            lambda: api.post(
                f"/api/v1/projects/{project.pk}/trajectories",
                {"file": SimpleUploadedFile("run.npz", npz_bytes(**trajectory_arrays(project.environment, 90, seed=3))),
                 "source": "policy"},
            ),
        )  # fmt: skip
        page_upload, _ = _within(
            60,
            lambda: pm.post(
                f"/projects/{project.pk}/upload/",
                {"file": SimpleUploadedFile("pm.npz", npz_bytes(**trajectory_arrays(project.environment, 60, seed=4))),
                 "source": "upload"},
                headers={"Accept": "application/json"},
            ),
        )  # fmt: skip
        export, _ = _within(
            60, lambda: api.post(f"/api/v1/projects/{project.pk}/exports/start", {}, content_type="application/json")
        )
        run, _ = _within(
            60,
            lambda: api.post(
                f"/api/v1/projects/{project.pk}/runs/start",
                {"ensemble_size": 1, "hyperparameters": {"max_epochs": 5}},
                content_type="application/json",
            ),
        )
    finally:
        os.kill(own_redis.proc.pid, signal.SIGCONT)

    assert upload.status_code == 201, upload.content
    assert upload_s < 30, f"the upload took {upload_s:.1f} s"
    assert page_upload.status_code == 201, page_upload.content
    assert export.status_code == 202, export.content
    assert run.status_code == 202, run.content
    new_clips = Clip.objects.filter(segment__trajectory_id__in=[upload.json()["id"], page_upload.json()["trajectory"]])
    assert new_clips.count() == 5 and {c.status for c in new_clips} == {Clip.Status.PENDING}

    def all_done():
        return (
            all(c.status == Clip.Status.READY for c in new_clips.all())
            and DatasetExport.objects.get(pk=export.json()["id"]).status == DatasetExport.Status.READY
            and RewardModelRun.objects.get(pk=run.json()["id"]).finished
        )

    def state() -> str:
        clips = sorted(new_clips.values_list("status", flat=True))
        export_status = DatasetExport.objects.get(pk=export.json()["id"]).status
        run_status = RewardModelRun.objects.get(pk=run.json()["id"]).status
        return f"clips {clips}, export {export_status}, run {run_status}"

    wait_until(
        all_done,
        timeout=180,
        what=lambda: f"the waiting work to finish once the broker answers ({state()})\n{workers.logs()}",
    )
    assert RewardModelRun.objects.get(pk=run.json()["id"]).status == RewardModelRun.Status.SUCCEEDED


def test_with_the_broker_down_synthetic_labeling_is_taken_back_with_a_note_not_a_500(own_redis, workers):
    """A labeling request has no outbox row a sweep could send again: it is taken back, and asked for again later."""
    workers.start()
    project = make_project(name="Broker outage, synthetic")
    trajectories = [trajectory_rollout(project=project, policy="random", steps=150, seed=s) for s in range(2)]
    mark_clips_ready(trajectories)
    pairs_sample(project=project, n=8, rng=np.random.default_rng(0))
    pm = Client()
    pm.force_login(make_user("pm", role=PROJECT_MANAGER))

    own_redis.stop()
    refused = pm.post(f"/projects/{project.pk}/runs/synthetic", {"teacher": "oracle", "n_labels": "5"}, follow=True)

    assert refused.status_code == 200
    assert NOT_QUEUED in " ".join(str(m) for m in refused.context["messages"])
    synthetic = SyntheticAnnotator.objects.get()
    assert not synthetic.busy and (synthetic.labels_requested, synthetic.labels_given) == (0, 0)
    assert synthetic.note == f"Gave 0 of 5 labels. {NOT_QUEUED}"  # the runs page offers to ask again

    own_redis.start()
    time.sleep(jobs.BROKER_RETRY_SECONDS)  # this process skips the broker for a while after a failure
    again = pm.post(f"/projects/{project.pk}/runs/synthetic", {"synthetic": synthetic.pk, "n_labels": "5"}, follow=True)
    assert "5 labels each are queued" in " ".join(str(m) for m in again.context["messages"])
    wait_until(
        lambda: SyntheticAnnotator.objects.get(pk=synthetic.pk).labels_given == 5,
        timeout=60,
        what=lambda: f"the synthetic annotator to give its labels\n{workers.logs()}",
    )
