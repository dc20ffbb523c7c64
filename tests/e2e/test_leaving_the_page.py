"""An annotator who leaves the label page gives its leases back: the pairs are free for others at once."""

import pytest

from annotation.access.roles import ANNOTATOR
from annotation.models import Assignment, Slot

from e2e_helpers import login, project_with_rendered_pairs
from factories import make_qualified, make_user, wait_until

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.browser, pytest.mark.worker, pytest.mark.slow]


def test_leaving_the_label_page_releases_the_pair_on_screen_and_the_one_ahead(celery_worker, live_server, page):
    project = project_with_rendered_pairs("Leaving project", 3, votes_per_pair=1, max_votes_per_pair=1)
    user = make_user("leaver", role=ANNOTATOR)
    make_qualified(user, project)
    login(page, live_server, "leaver", "test-pass-123")

    page.goto(f"{live_server.url}/projects/{project.pk}/label/")
    page.wait_for_selector("[data-pair-player][data-state=ready]", timeout=30_000)
    live = Assignment.objects.filter(annotator=user, state=Assignment.State.LIVE)
    wait_until(lambda: live.count() == 2, timeout=15, what="the pair on screen and the one ahead leased")
    held = set(live.values_list("pair_id", flat=True))
    assert Slot.objects.filter(pair_id__in=held, holder__isnull=False).count() == 2

    page.goto(f"{live_server.url}/")  # the annotator goes back to their projects
    wait_until(lambda: not live.exists(), timeout=10, what="both leases given back")
    assert not Slot.objects.filter(pair__project=project, holder__isnull=False).exists()
    assert Assignment.objects.filter(annotator=user, state=Assignment.State.EXPIRED).count() == 2
