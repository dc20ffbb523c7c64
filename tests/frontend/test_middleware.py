"""The lighter stock middlewares: the CSP header as django-csp sends it, and flash messages as Django keeps them.

annotation.core.middleware builds the settings' policy once a process; these check that what a browser
receives is still what django-csp would send: the same header on pages, JSON and media, the API
reference's wider policy, and a changed setting taking effect. The messages are made on first
use: one added before a redirect still survives a JSON request and is shown once.
"""

import pytest
from csp.utils import build_policy
from django.test import override_settings

from annotation.access.roles import ANNOTATOR, PROJECT_MANAGER

from factories import make_judged_pairs, make_project, make_ready_segments, make_user

pytestmark = pytest.mark.django_db


def test_pages_and_json_get_the_settings_policy(client):
    expected = build_policy()
    assert "default-src 'self'" in expected
    page = client.get("/accounts/login/")
    assert page.status_code == 200
    assert page["Content-Security-Policy"] == expected
    api = client.post("/api/v1/judgements", data={}, content_type="application/json")
    assert api.status_code in (401, 403)
    assert api["Content-Security-Policy"] == expected


def test_the_api_reference_keeps_its_own_wider_policy(client):
    client.force_login(make_user("pm", role=PROJECT_MANAGER))
    docs = client.get("/api/v1/docs")
    assert docs.status_code == 200
    header = docs["Content-Security-Policy"]
    assert "'unsafe-inline'" in header.split("style-src ")[1].split(";")[0]
    assert "worker-src" in header and "blob:" in header
    # ...and the next plain response is back to the settings' policy.
    assert client.get("/accounts/login/")["Content-Security-Policy"] == build_policy()


def test_a_changed_policy_setting_takes_effect(client, settings):
    client.get("/accounts/login/")  # the constant is built
    changed = {
        "DIRECTIVES": {**settings.CONTENT_SECURITY_POLICY["DIRECTIVES"], "img-src": ["'self'", "https://cdn.test"]}
    }
    with override_settings(CONTENT_SECURITY_POLICY=changed):
        assert "https://cdn.test" in client.get("/accounts/login/")["Content-Security-Policy"]
    assert "https://cdn.test" not in client.get("/accounts/login/")["Content-Security-Policy"]


def test_a_message_survives_a_json_request_and_is_shown_once(client):
    project = make_project()
    ann = make_user("ann", role=ANNOTATOR)
    make_judged_pairs(project, make_ready_segments(project, 4), [[(ann, "a")]])
    client.force_login(make_user("pm", role=PROJECT_MANAGER))
    started = client.post(f"/projects/{project.pk}/exports/", {"format": "jsonl"})
    assert started.status_code == 302
    # The page's status poll in between neither shows nor drops the message...
    assert client.get(f"/projects/{project.pk}/exports/status.json").status_code == 200
    page = client.get(f"/projects/{project.pk}/exports/").content.decode()
    assert page.count("Export v1 is queued") == 1
    # ...and once shown it is gone.
    assert "Export v1 is queued" not in client.get(f"/projects/{project.pk}/exports/").content.decode()
