"""Who gets into the PM pages: a project manager by group (not staff) reaches every page the home page links to."""

import re

import pytest
from django.test import Client

from annotation.access.roles import ANNOTATOR, ML_ENGINEER, PROJECT_MANAGER
from annotation.models import Membership

from factories import make_project, make_user

pytestmark = pytest.mark.django_db


def _pm_pages(pk: int) -> list[str]:
    return [
        f"/projects/{pk}/",
        f"/projects/{pk}/progress.json",
        f"/projects/{pk}/dashboard/",
        f"/projects/{pk}/runs/",
        f"/projects/{pk}/runs/status.json",
        "/projects/new/",
        f"/projects/{pk}/settings/",
        f"/projects/{pk}/invitations/",
        f"/projects/{pk}/upload/",
        f"/projects/{pk}/exports/",
        f"/projects/{pk}/exports/status.json",
        f"/projects/{pk}/gold/",
        f"/projects/{pk}/history/",
    ]


def test_a_pm_who_is_not_staff_follows_the_home_page_link_to_the_project_page_and_its_pm_pages():
    project = make_project(name="Hopper: hop")
    pm = make_user("grouped-pm", role=PROJECT_MANAGER)
    assert not pm.is_staff
    client = Client()
    client.force_login(pm)
    home = client.get("/").content.decode()
    link = re.search(rf'<a href="(/projects/{project.pk}/)">Hopper: hop</a>', home)
    assert link, "the home page lists the project with a link to its page"
    page = client.get(link.group(1))
    assert page.status_code == 200 and "Hopper: hop" in page.content.decode()
    assert client.get(f"/projects/{project.pk}/progress.json").json()["total"] == 0
    for url in _pm_pages(project.pk):
        assert client.get(url).status_code == 200, url


def test_an_annotator_is_refused_every_pm_page_with_a_page_that_says_what_to_do():
    project = make_project()
    annotator = make_user("ann", role=ANNOTATOR)
    Membership.objects.create(project=project, user=annotator)
    client = Client()
    client.force_login(annotator)
    for url in _pm_pages(project.pk):
        response = client.get(url)
        assert response.status_code == 403, url
        html = response.content.decode()
        assert "Only project managers can open this page." in html, url
        assert "ask an administrator" in html and 'href="/"' in html, url


def test_visitors_are_sent_to_the_login_page_from_every_pm_page():
    project = make_project()
    for url in [*_pm_pages(project.pk), "/account/api-tokens/"]:
        response = Client().get(url)
        assert response.status_code == 302 and response["Location"].startswith("/accounts/login/"), url


def test_the_tokens_page_is_for_pms_and_ml_engineers_and_tells_an_annotator_whom_to_ask():
    client = Client()
    for user, status in ((make_user("pm", role=PROJECT_MANAGER), 200), (make_user("ml", role=ML_ENGINEER), 200)):
        client.force_login(user)
        assert client.get("/account/api-tokens/").status_code == status
    client.force_login(make_user("ann", role=ANNOTATOR))
    refused = client.get("/account/api-tokens/")
    assert refused.status_code == 403
    assert "API tokens are for project managers and ML engineers." in refused.content.decode()
    assert client.post("/account/api-tokens/", {"name": "x", "scopes": ["read"]}).status_code == 403


def test_an_annotator_sees_only_projects_they_are_admitted_to():
    project = make_project()
    other = make_project()
    annotator = make_user("ann", role=ANNOTATOR)
    Membership.objects.create(project=project, user=annotator)
    client = Client()
    client.force_login(annotator)
    assert client.get(f"/projects/{project.pk}/work/").status_code == 200
    assert client.get(f"/projects/{other.pk}/work/").status_code == 404
    assert client.get(f"/projects/{other.pk}/label/").status_code == 404
