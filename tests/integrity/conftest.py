"""The integrity suite's site: the demo's gold pools rendered small and short, served by a live server over real HTTP.

Built once for the package (the demo's trajectories cut into 0.5 s segments and rendered at 64 px, so
bots that must wait for the clips to play do not make the suite slow) and committed, so the live
server's threads see it; the teardown empties the database, as a transactional test would.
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


#: Annotator accounts: 7 bots x 10 (two attempts each), the result-page bot's 20, honest ones, production bots,
#: the leak scanner's, spares.
ACCOUNTS = 120
#: Length of the suite's clips: watching is required, and every bot waits this long per item.
SEGMENT_SECONDS = 0.5
#: Honeypots among production pairs (a PM setting; the demo's 0.05 would need many more answers to judge a bot).
HONEYPOT_RATE = 0.2
#: Production pairs added to the demo's 120, so five accounts can each answer 100 different pairs.
EXTRA_PRODUCTION_PAIRS = 400


def _annotator(project: Project, username: str) -> tuple[str, str]:
    user = make_user(username, role=ANNOTATOR)
    Membership.objects.create(project=project, user=user)
    return username, "test-pass-123"


@pytest.fixture(scope="package")
def demo_site(django_db_setup, django_db_blocker, celery_worker):
    """The demo project (frontend.demo) with 0.5 s 64 px clips, no retry cooldown, honeypots at 20%, a live server."""
    import numpy as np
    from django.core.management import call_command
    from pytest_django.live_server_helper import LiveServer

    from frontend.demo import demo_project_build, demo_work_build
    from qualification.honeypots import pairs_sample_with_honeypots

    with django_db_blocker.unblock():
        project = demo_project_build(
            log=lambda _: None, name="Integrity demo", render_width=64, render_height=64,
            qualification_cooldown_minutes=0, segment_seconds=SEGMENT_SECONDS, honeypot_rate=HONEYPOT_RATE,
        )  # fmt: skip
        clips = Clip.objects.filter(segment__project=project)
        wait_until(
            lambda: not clips.exclude(status__in=[Clip.Status.READY, Clip.Status.FAILED]).exists(),
            timeout=900,
            interval=1.0,
            what="the demo's clips rendered",
        )
        demo_work_build(project=project, log=print)
        pairs_sample_with_honeypots(project=project, n=EXTRA_PRODUCTION_PAIRS, rng=np.random.default_rng(15))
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


@pytest.fixture(scope="package")
def accounts(demo_site):
    return Accounts(demo_site)
