"""Every main page passes axe-core with no serious or critical violation (axe from tests/e2e/node_modules, `make test-deps`)."""

from pathlib import Path

import pytest
from quality_fixtures import build_quality_project

from annotation.access.roles import ANNOTATOR
from qualification.services import attempt_start, gold_pair_create

from e2e_helpers import login
from factories import make_ready_segments, make_user

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.browser, pytest.mark.slow]

AXE = Path(__file__).resolve().parent / "node_modules" / "axe-core" / "axe.min.js"
BLOCKING = ("serious", "critical")


def axe_violations(page) -> list[str]:
    """axe-core's serious and critical violations on the page as it is now, one line each with the elements."""
    if not AXE.exists():
        pytest.fail(f"{AXE} is missing: run `make test-deps` (npm ci in tests/e2e).")
    page.add_script_tag(path=str(AXE))
    result = page.evaluate("async () => await axe.run(document, { resultTypes: ['violations'] })")
    return [
        f"{v['impact']} {v['id']}: {v['help']} — " + ", ".join(" ".join(n["target"]) for n in v["nodes"][:5])
        for v in result["violations"]
        if v["impact"] in BLOCKING
    ]


def test_the_main_pages_have_no_serious_or_critical_accessibility_violations(browser, live_server):
    qp = build_quality_project(
        seed=5, n_pairs=24, specs=[{"username": "ann", "accuracy": 0.9}, {"username": "bea", "accuracy": None}],
        n_segments=16, spread_days=1, pm_username="pm", project_fields={"qualification_size": 5},
    )  # fmt: skip
    project = qp.project
    newbie = make_user("newbie", role=ANNOTATOR)
    from annotation.models import Membership

    Membership.objects.create(project=project, user=newbie)
    test_segments = make_ready_segments(project, 10, seed=9)  # the test's own pool: honeypots are another one
    for i in range(5):
        gold_pair_create(
            project=project, segment_a=test_segments[2 * i], segment_b=test_segments[2 * i + 1], correct="a",
            explanation="Runs forward.", use="qualification",
        )  # fmt: skip
    attempt = attempt_start(annotator=newbie, project=project)

    found: dict[str, list[str]] = {}

    def check(page, path: str, ready: str | None = None) -> None:
        page.goto(f"{live_server.url}{path}")
        if ready:
            page.wait_for_selector(ready, state="attached", timeout=20_000)
        page.wait_for_timeout(500)  # scripts have drawn the page
        found[path] = axe_violations(page)

    def as_user(username: str):
        context = browser.new_context(
            viewport={"width": 1366, "height": 768}, bypass_csp=True
        )  # to inject axe; the pages keep their CSP
        page = context.new_page()
        login(page, live_server, username, "test-pass-123")
        return context, page

    anonymous = browser.new_context(
        viewport={"width": 1366, "height": 768}, bypass_csp=True
    )  # to inject axe; the pages keep their CSP
    check(anonymous.new_page(), "/accounts/login/")
    anonymous.close()

    context, page = as_user("pm")
    for path in ("/", f"/projects/{project.pk}/", f"/projects/{project.pk}/dashboard/",
                 f"/projects/{project.pk}/runs/", f"/projects/{project.pk}/history/", "/account/api-tokens/"):  # fmt: skip
        check(page, path)
    context.close()

    context, page = as_user(qp.annotators[0].user.username)
    check(page, "/")
    check(page, f"/projects/{project.pk}/work/")
    check(page, f"/projects/{project.pk}/label/", ready="[data-pair-player]:not([data-state=loading])")
    context.close()

    context, page = as_user("newbie")
    check(page, f"/projects/{project.pk}/label/", ready="[data-pair-player][data-state=error]")  # not qualified
    check(page, f"/projects/{project.pk}/qualification/{attempt.pk}/", ready="[data-pair-player]")
    context.close()

    bad = {path: v for path, v in found.items() if v}
    assert not bad, "axe-core found serious or critical violations:\n" + "\n".join(
        f"{path}\n  " + "\n  ".join(v) for path, v in bad.items()
    )
