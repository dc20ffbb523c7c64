"""The audit log: every change by PMs and admins with old and new values, on the project's History page and in the admin.

Regression for issue 16: the admin log recorded field names, not old values; judgements could be
edited and deleted in the admin.
"""

import uuid

import pytest
from auditlog.models import LogEntry
from django.contrib.contenttypes.models import ContentType
from django.test import Client

from annotation.access.invitations import invitation_create
from annotation.access.roles import ANNOTATOR, ML_ENGINEER, PROJECT_MANAGER
from annotation.access.tokens import token_create
from annotation.labeling.pairs import pair_create
from annotation.models import ApiToken, Invitation, Judgement, JudgementVoid, Membership, Pair, Project
from reward_models.models import RewardModelRun

from factories import make_judged_pairs, make_project, make_qualified, make_ready_segments, make_user

pytestmark = pytest.mark.django_db


def _client(user) -> Client:
    client = Client()
    client.force_login(user)
    return client


def _entries(model, pk) -> list[LogEntry]:
    ct = ContentType.objects.get_for_model(model)
    return list(LogEntry.objects.filter(content_type=ct, object_pk=str(pk)).order_by("timestamp", "id"))


@pytest.fixture
def judged():
    project = make_project()
    people = [make_user(f"a{i}{uuid.uuid4().hex[:5]}", role=ANNOTATOR) for i in range(3)]
    (pair,) = make_judged_pairs(project, make_ready_segments(project, 2), [[(p, "a") for p in people]])
    return project, pair


def test_a_pm_pausing_a_project_and_an_annotator_shows_on_history_with_old_and_new_values():
    project = make_project(name="Cheetah runs")
    other = make_project(name="Someone else's")
    pm = make_user("pm-ada", role=PROJECT_MANAGER)
    annotator = make_user("ann-bo", role=ANNOTATOR)
    membership = make_qualified(annotator, project)
    client = _client(pm)

    assert client.post(f"/projects/{project.pk}/status", {"status": "paused"}).status_code == 302
    client.post(f"/projects/{other.pk}/status", {"status": "paused"})
    response = client.post(
        f"/projects/{project.pk}/annotators/{annotator.pk}/status", {"action": "pause", "reason": "Too fast."}
    )
    assert response.status_code in (200, 302)

    (entry,) = [e for e in _entries(Project, project.pk) if e.action == LogEntry.Action.UPDATE]
    assert entry.actor == pm and entry.changes_dict["status"] == ["active", "paused"]
    assert entry.additional_data == {"project_id": project.pk}
    membership_change = [e for e in _entries(Membership, membership.pk) if e.action == LogEntry.Action.UPDATE][-1]
    assert membership_change.actor == pm
    assert membership_change.changes_dict["status"] == ["active", "paused"]

    page = client.get(f"/projects/{project.pk}/history/")
    assert page.status_code == 200
    html = page.content.decode().split("data-history", 1)[1]  # the table, not the flash messages above it
    assert "pm-ada" in html and "Cheetah runs" in html
    assert '<span class="old">Active</span> → <span class="new">Paused</span>' in html
    assert "Too fast." in html  # the membership's reason, as its new value
    assert "Someone else" not in html  # the other project's change is on its own page


def test_a_void_made_in_the_admin_is_on_history_and_judgements_stay_read_only(judged):
    project, pair = judged
    admin_user = make_user("root", is_staff=True, is_superuser=True)
    client = _client(admin_user)
    target = Judgement.objects.filter(pair=pair).first()
    changelist = "/admin/annotation/judgement/"

    # Read-only for a superuser too: no delete action, no save, no delete page.
    page = client.get(changelist).content.decode()
    assert "delete_selected" not in page and 'value="void"' in page
    change_url = f"{changelist}{target.pk}/change/"
    assert 'name="_save"' not in client.get(change_url).content.decode()
    assert client.post(change_url, {"choice": "b"}).status_code == 403
    assert client.get(f"{changelist}{target.pk}/delete/").status_code == 403
    assert client.post(f"{changelist}{target.pk}/delete/", {"post": "yes"}).status_code == 403
    assert client.get(f"/admin/annotation/preference/{pair.preference.pk}/delete/").status_code == 403

    # The void action asks for a reason first and voids nothing without one.
    form = client.post(changelist, {"action": "void", "_selected_action": [target.pk]})
    assert form.status_code == 200 and "Reason" in form.content.decode()
    client.post(changelist, {"action": "void", "_selected_action": [target.pk], "apply": "1", "reason": ""})
    assert not JudgementVoid.objects.exists()
    done = client.post(
        changelist,
        {"action": "void", "_selected_action": [target.pk], "apply": "1", "reason": "Shared account."},
        follow=True,
    )
    assert "Voided 1 judgements" in done.content.decode()
    void = JudgementVoid.objects.get(judgement=target)
    assert (void.author, void.reason) == (admin_user, "Shared account.")
    pair.refresh_from_db()
    assert pair.votes == 2 and pair.state == Pair.State.OPEN
    # Still listed in the admin, marked voided.
    assert Judgement.with_voided.filter(pair=pair).count() == 3
    assert f"{changelist}{target.pk}/change/" in client.get(f"{changelist}?voided=yes").content.decode()
    assert f"{changelist}{target.pk}/change/" not in client.get(f"{changelist}?voided=no").content.decode()

    html = client.get(f"/projects/{project.pk}/history/").content.decode().split("data-history", 1)[1]
    assert "judgement void" in html and "Shared account." in html and "root" in html
    assert f"on pair {pair.pk}" in html and "Deleted" not in html  # the voided judgement is named, not "deleted"
    assert "annotation.Judgement.None" not in html  # a new row lists its values, not its reverse relations


def test_user_changes_by_an_admin_keep_old_and_new_values_and_secrets_are_masked():
    root = make_user("root", is_staff=True, is_superuser=True)
    client = _client(root)
    target = make_user("bea", email="bea@example.org")
    response = client.post(
        f"/admin/auth/user/{target.pk}/change/",
        {"username": "bea", "email": "bea@example.org", "is_active": "on", "is_staff": "on", "date_joined_0": "2026-01-01",
         "date_joined_1": "00:00:00", "initial-date_joined_0": "2026-01-01", "initial-date_joined_1": "00:00:00"},
    )  # fmt: skip
    assert response.status_code == 302, response.content.decode()[:2000]
    change = [e for e in _entries(type(target), target.pk) if e.action == LogEntry.Action.UPDATE][-1]
    assert change.actor == root and change.changes_dict["is_staff"] == ["False", "True"]

    target.set_password("another-long-pass-phrase")
    target.save()
    password = [e for e in _entries(type(target), target.pk) if "password" in (e.changes_dict or {})][-1]
    assert target.password not in str(password.changes) and "(secret, changed)" in str(password.changes)

    project = make_project()
    invitation = invitation_create(project=project)
    (created,) = _entries(Invitation, invitation.pk)
    assert invitation.token not in str(created.changes)

    pm = make_user("pm-cy", role=PROJECT_MANAGER)
    pm_client = _client(pm)
    pm_client.post("/account/api-tokens/", {"name": "laptop", "scopes": ["read"]})
    token = ApiToken.objects.get(user=pm)
    pm_client.post(f"/account/api-tokens/{token.pk}/revoke")
    revoked = [e for e in _entries(ApiToken, token.pk) if "revoked_at" in (e.changes_dict or {})][-1]
    assert revoked.actor == pm
    assert token.key_hash not in str([e.changes for e in _entries(ApiToken, token.pk)])

    # The admin lists the entries (superusers), with the values.
    page = client.get("/admin/auditlog/logentry/")
    assert page.status_code == 200 and "bea" in page.content.decode()


def test_history_is_for_project_managers_only():
    project = make_project()
    annotator = make_user("ann", role=ANNOTATOR)
    assert _client(annotator).get(f"/projects/{project.pk}/history/").status_code == 403
    assert Client().get(f"/projects/{project.pk}/history/").status_code == 302
    empty = _client(make_user("pm", role=PROJECT_MANAGER)).get(f"/projects/{project.pk}/history/")
    assert empty.status_code == 200 and "project" in empty.content.decode()


def test_a_change_made_with_an_api_token_names_the_tokens_owner():
    """The token is authenticated inside the DRF view, after the middleware ran: the actor is read when logging."""
    project = make_project()
    run = RewardModelRun.objects.create(project=project)
    engineer = make_user("mle-dee", role=ML_ENGINEER)
    _, secret = token_create(user=engineer, name="laptop", can_read=True, can_write=True)
    response = Client(headers={"Authorization": f"Token {secret}"}).post(f"/api/v1/runs/{run.pk}/cancel")
    assert response.status_code == 200, response.content
    (cancel,) = [e for e in _entries(RewardModelRun, run.pk) if e.action == LogEntry.Action.UPDATE]
    assert cancel.actor == engineer and cancel.changes_dict["status"] == ["queued", "cancelled"]
    html = _client(make_user("pm", role=PROJECT_MANAGER)).get(f"/projects/{project.pk}/history/").content.decode()
    assert "mle-dee" in html and "Cancelled" in html


def test_new_pairs_are_not_logged_but_a_change_to_one_is():
    """Tasks sample pairs by the thousand; the log keeps what a person changed on one."""
    project = make_project()
    segs = make_ready_segments(project, 2)
    pair = pair_create(project=project, segment_a=segs[0], segment_b=segs[1])
    assert _entries(Pair, pair.pk) == []
    pair.priority = 3.0
    pair.save()
    (entry,) = _entries(Pair, pair.pk)
    assert entry.action == LogEntry.Action.UPDATE and entry.changes_dict == {"priority": ["0.0", "3.0"]}


def test_the_actor_and_address_of_a_request_stay_with_that_request():
    """Two PMs one after the other, then a change from a shell: each entry names who made it, the last nobody.

    The actor lives in a context variable set for the request and reset after it (one receiver
    connected once, annotation.access.audit), so a worker thread's next request or a command run
    later cannot inherit it.
    """
    project = make_project(name="Hopper hops")
    first, second = make_user("pm-first", role=PROJECT_MANAGER), make_user("pm-second", role=PROJECT_MANAGER)
    _client(first).post(f"/projects/{project.pk}/status", {"status": "paused"}, REMOTE_ADDR="10.0.0.1")
    _client(second).post(f"/projects/{project.pk}/status", {"status": "active"}, REMOTE_ADDR="10.0.0.2")
    project.refresh_from_db()
    project.status = Project.Status.PAUSED
    project.save()

    updates = [e for e in _entries(Project, project.pk) if e.action == LogEntry.Action.UPDATE]
    assert [(e.actor, e.remote_addr, e.changes_dict["status"][1]) for e in updates] == [
        (first, "10.0.0.1", "paused"),
        (second, "10.0.0.2", "active"),
        (None, None, "paused"),
    ]
