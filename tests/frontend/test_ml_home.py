"""An ML engineer's home page: their projects with what the API holds, and how to start (was the annotators' empty page)."""

import pytest
from django.test import Client

from annotation.access.roles import ML_ENGINEER
from annotation.models import Membership

from factories import make_project, make_user

pytestmark = pytest.mark.django_db


def test_an_ml_engineer_sees_their_projects_and_the_way_into_the_api():
    mine = make_project(name="Cheetah rewards")
    theirs = make_project(name="Someone else's project")
    engineer = make_user("ml-ines", role=ML_ENGINEER, open_tenancy=False)
    Membership.objects.create(project=mine, user=engineer, role=Membership.Role.ML_ENGINEER)
    client = Client()
    client.force_login(engineer)

    page = client.get("/")
    html = page.content.decode()
    assert page.status_code == 200
    assert "Cheetah rewards" in html and "Someone else" not in html
    assert f'href="/projects/{mine.pk}/loop/"' in html
    assert 'href="/account/api-tokens/"' in html and 'href="/api/v1/docs"' in html
    assert "client.export_dataset" in html
    assert "Ask your project manager for an invitation link" not in html  # the annotators' empty page
    # The links lead somewhere an ML engineer may go.
    assert client.get(f"/projects/{mine.pk}/loop/").status_code == 200
    assert client.get("/api/v1/docs").status_code == 200
    assert client.get(f"/projects/{theirs.pk}/loop/").status_code == 404


def test_an_ml_engineer_on_no_project_is_told_whom_to_ask():
    engineer = make_user("ml-new", role=ML_ENGINEER, open_tenancy=False)
    client = Client()
    client.force_login(engineer)
    html = client.get("/").content.decode()
    assert "You are on no project yet" in html and "project's manager" in html
