"""The Content-Security-Policy: every page works under it and Chromium reports no violation."""

import os
from pathlib import Path

import pytest

from annotation.access.roles import ANNOTATOR, PROJECT_MANAGER
from annotation.models import Membership

from e2e_helpers import login
from factories import make_project, make_ready_segments, make_user

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.browser, pytest.mark.slow]

#: Where the screenshots go, when CLIPWISE_SCREENSHOTS names a folder.
SHOTS = os.environ.get("CLIPWISE_SCREENSHOTS")


def _watch(page) -> list[str]:
    """Collect CSP violations: the console's messages and the page's securitypolicyviolation events."""
    seen: list[str] = []
    page.on(
        "console",
        lambda m: seen.append(m.text) if "Content Security Policy" in m.text or "Content-Security" in m.text else None,
    )
    page.add_init_script(
        "document.addEventListener('securitypolicyviolation',"
        " e => console.error('Content Security Policy violation: ' + e.violatedDirective + ' ' + e.blockedURI));"
    )
    return seen


def _visit(page, url: str, ready: str, name: str) -> None:
    response = page.goto(url)
    assert response.status == 200, f"{url}: {response.status}"
    assert "default-src 'self'" in response.headers["content-security-policy"]
    page.wait_for_selector(ready, timeout=20_000)
    page.wait_for_timeout(300)
    if SHOTS:
        Path(SHOTS).mkdir(parents=True, exist_ok=True)
        page.screenshot(path=f"{SHOTS}/{name}.png", full_page=False)


def test_the_pages_work_under_the_csp_without_violations(live_server, page):
    project = make_project(name="CSP project")
    make_ready_segments(project, 2)
    make_user("root", password="test-pass-123", is_staff=True, is_superuser=True)
    pm = make_user("pm", role=PROJECT_MANAGER, password="test-pass-123")
    seen = _watch(page)

    login(page, live_server, "root", "test-pass-123")
    _visit(page, f"{live_server.url}/", "h1", "home")
    _visit(page, f"{live_server.url}/projects/{project.pk}/dashboard/", "h1", "dashboard")
    _visit(page, f"{live_server.url}/projects/{project.pk}/gold/", "[data-gold-form]", "gold")
    # Its module runs under the CSP: picking two clips loads them into the player.
    values = page.eval_on_selector_all("select[name=left] option[value]:not([value=''])", "os => os.map(o => o.value)")
    page.select_option("select[name=left]", values[0])
    page.select_option("select[name=right]", values[1])
    page.wait_for_selector("[data-gold-player] video[data-side=right]", state="attached")
    _visit(page, f"{live_server.url}/admin/", "#content", "admin")
    _visit(page, f"{live_server.url}/admin/annotation/project/{project.pk}/change/", "#project_form", "admin-project")
    _visit(page, f"{live_server.url}/api/v1/docs", ".swagger-ui .info .title", "swagger")
    _visit(page, f"{live_server.url}/api/v1/redoc", "redoc h1", "redoc")
    assert "Clipwise API" in page.inner_text("redoc h1")
    page.goto(f"{live_server.url}/account/api-tokens/")
    page.fill("input[name=name]", "laptop")
    with page.expect_navigation():
        page.click("button.primary[type=submit]")
    page.wait_for_selector("#token-secret")
    assert page.evaluate("document.activeElement.id") == "token-secret"
    assert page.evaluate("(() => { const i = document.getElementById('token-secret'); return i.selectionEnd - i.selectionStart; })()") > 20  # fmt: skip
    assert pm.pk
    assert not seen, "\n".join(seen)


def test_the_labeling_page_works_under_the_csp(live_server, page):
    project = make_project(name="CSP labeling")
    make_ready_segments(project, 2)
    annotator = make_user("ann", role=ANNOTATOR, password="test-pass-123")
    Membership.objects.create(project=project, user=annotator)
    seen = _watch(page)
    login(page, live_server, "ann", "test-pass-123")
    _visit(page, f"{live_server.url}/projects/{project.pk}/label/", "main", "label")
    _visit(page, f"{live_server.url}/accounts/login/", "form", "login")
    assert not seen, "\n".join(seen)
