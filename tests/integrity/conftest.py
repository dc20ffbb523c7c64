"""The integrity suite's site: the demo's gold pools rendered small, served by a live server over real HTTP.

Built once per module (rendering 124 clips takes a while even at 64 px) and committed, so the live
server's thread sees it; the module's teardown empties the database, as a transactional test would.
The tests themselves run inside pytest-django's usual per-test transaction (``django_db``): whatever
they write there the server cannot see, so the annotator accounts are made up front, committed.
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
    accounts: list[tuple[str, str]]
    """(username, password) of annotators admitted to the project, not qualified; each test takes fresh ones."""


#: Annotator accounts made for the module: 7 bots x 10, the result-page bot's 20, the honest one, spares.
ACCOUNTS = 100


def _annotator(project: Project, username: str) -> tuple[str, str]:
    user = make_user(username, role=ANNOTATOR)
    Membership.objects.create(project=project, user=user)
    return username, "test-pass-123"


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
        accounts = [_annotator(project, f"bot-{k}") for k in range(ACCOUNTS)]
        server = LiveServer("localhost:0")
        server._live_server_modified_settings.enable()
        try:
            yield Site(url=server.url, project=project, accounts=accounts)
        finally:
            server._live_server_modified_settings.disable()
            server.stop()
            call_command("flush", interactive=False, verbosity=0)


class Accounts:
    """Hands out the module's fresh annotator accounts, one per bot account."""

    def __init__(self, site: Site) -> None:
        self._left = list(site.accounts)

    def make(self, prefix: str = "") -> tuple[str, str]:
        assert self._left, f"raise ACCOUNTS in {__name__}"
        return self._left.pop(0)


@pytest.fixture(scope="module")
def accounts(demo_site):
    return Accounts(demo_site)
