"""Sessions are kept in process memory for a few seconds; this process's logouts and saves drop them at once."""

import pytest
from django.conf import settings
from django.contrib.sessions.models import Session
from django.test import Client

from annotation.access import session_store
from annotation.access.roles import ANNOTATOR
from annotation.core import cache as cache_module
from annotation.labeling.pairs import pair_create

from factories import make_project, make_qualified, make_ready_segments, make_user

pytestmark = pytest.mark.django_db


@pytest.fixture
def signed_in():
    project = make_project()
    segs = make_ready_segments(project, 2)
    pair_create(project=project, segment_a=segs[0], segment_b=segs[1])
    user = make_user("dora", role=ANNOTATOR)
    make_qualified(user, project)
    client = Client()
    client.force_login(user)
    return project, client


def test_the_engine_is_the_default():
    assert settings.SESSION_ENGINE == "annotation.access.session_store"


def test_a_logout_in_this_process_signs_out_at_once(signed_in):
    project, client = signed_in
    key = client.cookies[settings.SESSION_COOKIE_NAME].value
    assert client.get("/").status_code == 200  # loads the session into this process
    assert session_store.SESSIONS.get(key) is not None
    stale = Client()
    stale.cookies[settings.SESSION_COOKIE_NAME] = key  # the same cookie, kept by someone else
    client.post("/accounts/logout/")
    assert session_store.SESSIONS.get(key) is None
    r = stale.post(f"/api/v1/projects/{project.pk}/next-pair")
    assert r.status_code == 403 and r.json()["code"] == "not_authenticated"


def test_a_session_deleted_by_another_process_is_trusted_for_at_most_the_cache_window(signed_in, monkeypatch):
    project, client = signed_in
    key = client.cookies[settings.SESSION_COOKIE_NAME].value
    url = f"/api/v1/projects/{project.pk}/next-pair"
    assert client.post(url).status_code == 200
    # Another web process signs the session out: the database forgets it, this process does not know.
    Session.objects.filter(session_key=key).delete()
    assert client.post(url).status_code == 204  # still signed in here (no more work for her, though)
    later = cache_module.time.monotonic() + session_store.SESSION_CACHE_SECONDS + 0.1
    monkeypatch.setattr(cache_module.time, "monotonic", lambda: later)
    r = client.post(url)
    assert r.status_code == 403 and r.json()["code"] == "not_authenticated"


def test_each_request_gets_its_own_copy_and_a_save_replaces_the_cached_one(signed_in):
    _, client = signed_in
    key = client.cookies[settings.SESSION_COOKIE_NAME].value
    first = session_store.SessionStore(key)
    first["note"] = "changed in one request, not saved"
    assert "note" not in session_store.SessionStore(key).load()
    first.save()
    assert session_store.SessionStore(key).load()["note"] == "changed in one request, not saved"
