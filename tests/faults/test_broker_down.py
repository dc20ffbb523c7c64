"""The broker unreachable: votes are saved; uploads, exports and runs are accepted and complete once it is back."""

import uuid

import pytest
from django.core.files.uploadedfile import SimpleUploadedFile
from django.test import Client

from annotation.access.roles import ANNOTATOR, ML_ENGINEER
from annotation.access.tokens import token_create
from annotation.labeling.pairs import pair_create
from annotation.media.trajectories import trajectory_rollout
from annotation.models import Clip, DatasetExport, Judgement
from reward_models.models import RewardModelRun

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

    wait_until(all_done, timeout=120, what=f"the sweep to publish the waiting work again\n{workers.logs()}")
    assert RewardModelRun.objects.get(pk=run.json()["id"]).status == RewardModelRun.Status.SUCCEEDED
