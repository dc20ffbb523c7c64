"""The integrity suite's site: the demo's gold pools rendered small, served by a live server over real HTTP.

Built once per module (rendering 124 clips takes a while even at 64 px), so the tests here do not use
pytest-django's per-test database fixtures: they read the database through ``django_db_blocker`` and
the module's teardown empties it, as a transactional test would.
"""

from dataclasses import dataclass

import pytest

from annotation.access.roles import ANNOTATOR
from annotation.models import Clip, Membership, Project

from factories import make_user, wait_until


@dataclass
class Site:
    """The running site and the demo project on it."""

    url: str
    project: Project


@pytest.fixture(scope="module")
def demo_site(django_db_setup, django_db_blocker, celery_worker):
    """The demo project (frontend.demo) with 64 px clips, no retry cooldown, and a live server."""
    from django.core.management import call_command
    from pytest_django.live_server_helper import LiveServer

    from frontend.demo import demo_project_build, demo_work_build

    with django_db_blocker.unblock():
        project = demo_project_build(
            log=lambda _: None, name="Integrity demo", render_width=64, render_height=64,
            qualification_cooldown_minutes=0,
        )  # fmt: skip
        clips = Clip.objects.filter(segment__project=project)
        wait_until(
            lambda: not clips.exclude(status__in=[Clip.Status.READY, Clip.Status.FAILED]).exists(),
            timeout=900,
            interval=1.0,
            what="the demo's clips rendered",
        )
        demo_work_build(project=project, log=print)
        server = LiveServer("localhost:0")
        server._live_server_modified_settings.enable()
        try:
            yield Site(url=server.url, project=project)
        finally:
            server._live_server_modified_settings.disable()
            server.stop()
            call_command("flush", interactive=False, verbosity=0)


@pytest.fixture(scope="module")
def db_open(django_db_blocker):
    """Database access for the module's tests (the data is the module's, not a test's)."""
    with django_db_blocker.unblock():
        yield


class Accounts:
    """Fresh annotator accounts admitted to the demo project."""

    def __init__(self, project: Project) -> None:
        self.project = project
        self.n = 0

    def make(self, prefix: str) -> tuple[str, str]:
        self.n += 1
        username = f"{prefix}-{self.n}"
        user = make_user(username, role=ANNOTATOR)
        Membership.objects.create(project=self.project, user=user)
        return username, "test-pass-123"


@pytest.fixture(scope="module")
def accounts(demo_site, db_open):
    return Accounts(demo_site.project)
