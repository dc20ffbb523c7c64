"""An answer sent while the server fails is retried with the same client id and saved once; the annotator is told."""

import pytest

from annotation.access.roles import ANNOTATOR
from annotation.models import Judgement

from e2e_helpers import login, project_with_rendered_pairs
from factories import make_qualified, make_user

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.browser, pytest.mark.worker, pytest.mark.slow]


def test_an_answer_that_meets_server_errors_is_retried_and_saved_once(celery_worker, live_server, page):
    project = project_with_rendered_pairs("Retry project", 2, votes_per_pair=1, max_votes_per_pair=1)
    user = make_user("patient", role=ANNOTATOR)
    make_qualified(user, project)
    login(page, live_server, "patient", "test-pass-123")
    failures = {"left": 3, "client_ids": []}

    def flaky(route):
        failures["client_ids"].append(route.request.post_data_json["client_id"])
        if failures["left"] > 0:
            failures["left"] -= 1
            return route.fulfill(status=503, content_type="application/json", body='{"detail": "busy"}')
        return route.continue_()

    page.route("**/api/v1/judgements", flaky)
    page.goto(f"{live_server.url}/projects/{project.pk}/label/")
    page.wait_for_selector("[data-pair-player][data-state=ready]", timeout=30_000)
    page.keyboard.press("ArrowLeft")
    # After the third failure the page says it is still trying (label.js warns before its third wait).
    page.wait_for_selector(".toast-warn", timeout=10_000)
    assert "still trying to save your answer" in page.locator(".toast-warn").inner_text()
    # Playwright's sync API runs the route handler only while this thread waits in it: wait there.
    saved = Judgement.objects.filter(annotator=user)
    for _ in range(100):
        if saved.exists():
            break
        page.wait_for_timeout(200)
    assert saved.count() == 1, "the answer was saved once"
    assert len(failures["client_ids"]) == 4 and len(set(failures["client_ids"])) == 1
    assert page.locator(".toast-error").count() == 0
