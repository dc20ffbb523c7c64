"""The PM pages' server side: the download is an attachment, a revoked link lets nobody in, the preview is sanitised."""

import pytest
from django.test import Client

from annotation.access.invitations import annotator_sign_up, invitation_create
from annotation.access.roles import ANNOTATOR, PROJECT_MANAGER
from annotation.core.errors import ClipwiseError
from annotation.datasets.exports import export_build, export_create
from annotation.datasets.filters import DatasetFilters
from annotation.quality.project_settings import project_create, project_update

from factories import make_judged_pairs, make_project, make_qualified, make_ready_segments, make_user

pytestmark = pytest.mark.django_db


def _pm_client() -> Client:
    client = Client()
    client.force_login(make_user("pm", role=PROJECT_MANAGER))
    return client


def test_a_ready_export_downloads_as_an_attachment_and_an_unready_one_is_not_found():
    project = make_project()
    ann = make_user("ann", role=ANNOTATOR)
    make_judged_pairs(project, make_ready_segments(project, 4), [[(ann, "a")], [(ann, "b")]])
    export = export_create(project=project, user=None, filters=DatasetFilters())
    client = _pm_client()
    url = f"/projects/{project.pk}/exports/{export.pk}/download"
    assert client.get(url).status_code == 404
    export_build(export_id=export.pk)
    response = client.get(url)
    assert response.status_code == 200
    assert response["Content-Disposition"] == f'attachment; filename="clipwise-project-{project.pk}-v1.zip"'
    assert b"".join(response.streaming_content)[:2] == b"PK"
    assert client.get(f"/projects/{project.pk}/exports/status.json").json()["exports"][0]["status"] == "ready"


def test_a_revoked_link_refuses_sign_up_with_a_message_that_says_to_ask_for_a_new_one():
    project = make_project()
    invitation = invitation_create(project=project)
    client = _pm_client()
    client.post(f"/projects/{project.pk}/invitations/{invitation.pk}/revoke")
    with pytest.raises(ClipwiseError, match="withdrawn"):
        annotator_sign_up(token=invitation.token, username="late", password="a-long-pass-phrase")


def test_the_instructions_preview_renders_markdown_and_drops_scripts():
    client = _pm_client()
    html = client.post("/markdown/preview", {"text": "**bold** <script>alert(1)</script>"}).json()["html"]
    assert "<strong>bold</strong>" in html and "<script" not in html


def test_project_names_are_unique_whatever_the_case_and_more_votes_raise_the_vote_limit():
    project_create(created_by=None, values={"name": "Hopper", "currency": "usd"})
    with pytest.raises(ClipwiseError) as refused:
        project_create(created_by=None, values={"name": "hopper"})
    assert refused.value.field == "name"
    project = make_project(votes_per_pair=3, max_votes_per_pair=5)
    project_update(project=project, values={"votes_per_pair": 9})
    project.refresh_from_db()
    assert (project.votes_per_pair, project.max_votes_per_pair) == (9, 9)


def test_the_annotator_page_shows_their_judgements_and_pausing_needs_a_reason():
    project = make_project()
    ann = make_user("ann", role=ANNOTATOR)
    membership = make_qualified(ann, project)
    make_judged_pairs(project, make_ready_segments(project, 4), [[(ann, "a")], [(ann, "b")], [(ann, "equal")]])
    client = _pm_client()
    page = client.get(f"/projects/{project.pk}/annotators/{ann.pk}/").content.decode()
    assert page.count("data-judgement=") == 3
    assert "3 of 3" in page  # agrees with the outcome of each (one vote per pair)
    url = f"/projects/{project.pk}/annotators/{ann.pk}/status"
    client.post(url, {"action": "pause", "reason": ""})
    membership.refresh_from_db()
    assert membership.status == "active"
    client.post(url, {"action": "pause", "reason": "too fast"})
    membership.refresh_from_db()
    assert (membership.status, membership.status_reason) == ("paused", "too fast")
