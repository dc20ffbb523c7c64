"""Bad input answers 400 naming the field, never 500; and an API 500 is JSON with the uniform body."""

import json

import pytest
from django.core.files.uploadedfile import SimpleUploadedFile
from django.test import Client, override_settings
from django.urls import include, path
from rest_framework.permissions import AllowAny
from rest_framework.views import APIView

from annotation.access.roles import ML_ENGINEER
from annotation.access.tokens import token_create
from annotation.api.base import MlApi
from annotation.core.errors import ClipwiseError
from annotation.media.trajectories import trajectory_create_from_upload
from annotation.models import Trajectory

from factories import make_project, make_user, npz_bytes, trajectory_arrays


class _BrokenApi(MlApi):
    """An ML endpoint with a bug: it raises what no handler knows."""

    def get(self, request):
        raise KeyError("a bug")


class _BrokenDefaultApi(APIView):
    """A DRF view on the project's default exception handler, with a bug."""

    permission_classes = [AllowAny]

    def get(self, request):
        raise ZeroDivisionError


def _broken_plain_view(request):
    raise RuntimeError("a bug outside DRF")


def _plain_page(request):
    raise RuntimeError("a bug in a page")


urlpatterns = [
    path("api/v1/test-broken", _BrokenApi.as_view()),
    path("api/v1/test-broken-default", _BrokenDefaultApi.as_view()),
    path("api/v1/test-broken-plain", _broken_plain_view),
    path("test-broken-page", _plain_page),
    path("", include("config.urls")),
]
handler400 = "annotation.core.http.bad_request"
handler500 = "annotation.core.http.server_error"


@pytest.fixture
def ml_client():
    _, secret = token_create(user=make_user("mle", role=ML_ENGINEER), name="t", can_read=True, can_write=True)
    return Client(headers={"Authorization": f"Token {secret}"})


def _upload(client, project, **fields):
    arrays = trajectory_arrays(project.environment, 60, seed=len(fields))
    body = {"file": SimpleUploadedFile("run.npz", npz_bytes(**arrays)), "source": "policy", **fields}
    return client.post(f"/api/v1/projects/{project.pk}/trajectories", body)


def _nested(depth: int) -> str:
    return '{"a":' * depth + "1" + "}" * depth


@pytest.mark.django_db
@pytest.mark.parametrize(
    ("metadata", "problem"),
    [
        (_nested(30), "deeper than 20 levels"),
        (_nested(100_000), "deeper than 20 levels"),
        ("[" * 100_000 + "]" * 100_000, "deeper than 20 levels"),
        ('{"note": "a\\u0000b"}', "NUL character"),
        ('{"a\\u0000": 1}', "NUL character"),
        ('{"note": "\\ud800"}', "lone surrogate"),
        (json.dumps({"blob": "x" * 70_000}), "the limit is 65536"),
        ("not json", "Value must be valid JSON"),
    ],
)
def test_upload_metadata_that_cannot_be_stored_is_a_400_naming_metadata(ml_client, metadata, problem):
    project = make_project()
    response = _upload(ml_client, project, metadata=metadata)
    assert response.status_code == 400, response.content[:300]
    body = response.json()
    assert body["field"] == "metadata" and problem in body["detail"], body
    assert not Trajectory.objects.exists()


@pytest.mark.django_db
@pytest.mark.parametrize("step", [2**63, 2**64, 10**30])
def test_a_training_step_beyond_64_bits_is_a_400(ml_client, step):
    project = make_project()
    response = _upload(ml_client, project, training_step=str(step))
    assert response.status_code == 400, response.content[:300]
    assert response.json()["field"] == "training_step"
    assert not Trajectory.objects.exists()


@pytest.mark.django_db
def test_the_largest_64_bit_training_step_and_plain_metadata_are_kept(ml_client):
    project = make_project()
    response = _upload(ml_client, project, training_step=str(2**63 - 1), metadata='{"run": "ppo", "lr": [1, 2]}')
    assert response.status_code == 201, response.content[:300]
    trajectory = Trajectory.objects.get()
    assert trajectory.training_step == 2**63 - 1 and trajectory.metadata == {"run": "ppo", "lr": [1, 2]}


@pytest.mark.django_db
def test_the_upload_service_refuses_the_same_input_for_every_caller():
    project = make_project()
    data = npz_bytes(**trajectory_arrays(project.environment, 60))
    with pytest.raises(ClipwiseError, match="2\\^63") as caught:
        trajectory_create_from_upload(project=project, fileobj=data, training_step=2**63)
    assert caught.value.field == "training_step"
    with pytest.raises(ClipwiseError, match="NUL") as caught:
        trajectory_create_from_upload(project=project, fileobj=data, metadata={"x": ["\x00"]})
    assert caught.value.field == "metadata"
    assert not Trajectory.objects.exists()


@pytest.mark.django_db
@override_settings(ROOT_URLCONF=__name__)
@pytest.mark.parametrize("url", ["/api/v1/test-broken", "/api/v1/test-broken-default", "/api/v1/test-broken-plain"])
def test_an_api_500_is_json_with_the_uniform_body(ml_client, url, caplog):
    ml_client.raise_request_exception = False
    response = ml_client.get(url)
    assert response.status_code == 500
    assert response["Content-Type"] == "application/json"
    body = response.json()
    assert body["code"] == "server_error" and "administrator" in body["detail"]
    assert "a bug" not in response.content.decode() and "Traceback" not in response.content.decode()


@pytest.mark.django_db
@override_settings(ROOT_URLCONF=__name__)
def test_a_page_500_is_still_the_html_error_page(client):
    client.raise_request_exception = False
    response = client.get("/test-broken-page")
    assert response.status_code == 500 and "text/html" in response["Content-Type"]


def test_the_handlers_are_those_of_the_site():
    from config import urls

    assert urls.handler500 == handler500 and urls.handler400 == handler400
