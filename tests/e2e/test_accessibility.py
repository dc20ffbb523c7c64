"""Every main page passes axe-core with no serious or critical violation (axe from tests/e2e/node_modules, `make test-deps`).

The PM pages are also walked with the Tab key: every visible control (link, button, field, one
radio per group) must take the focus in turn, so a PM can work them by keyboard alone.
"""

import os
from pathlib import Path

import pytest
from quality_fixtures import build_quality_project

from annotation.access.invitations import invitation_create
from annotation.access.roles import ANNOTATOR, ML_ENGINEER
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


#: Marks each visible, enabled control the Tab key should reach; returns how many and their descriptions.
MARK_CONTROLS_JS = """() => {
  const shown = (el) => el.getClientRects().length > 0 && getComputedStyle(el).visibility !== 'hidden';
  const seen = new Set();
  const out = [];
  for (const el of document.querySelectorAll('a[href], button, input, select, textarea, [tabindex]')) {
    if (el.disabled || el.tabIndex < 0 || el.type === 'hidden' || !shown(el)) continue;
    // Inside a closed menu (details): reached once its summary is opened with Enter, not by Tab alone.
    const closed = el.closest('details:not([open])');
    if (closed && el !== closed.querySelector('summary')) continue;
    const group = el.type === 'radio' ? 'radio:' + el.name : null;  // Tab stops once per radio group
    if (group && seen.has(group)) { el.dataset.tabKey = group; continue; }
    if (group) seen.add(group);
    const key = group || 'c' + out.length;
    el.dataset.tabKey = key;
    const name = (el.getAttribute('aria-label') || el.textContent || el.name || el.id || '').trim().slice(0, 40);
    out.push([key, el.tagName.toLowerCase() + ' ' + JSON.stringify(name)]);
  }
  return out;
}"""


def tab_order_misses(page) -> list[str]:
    """The visible controls that pressing Tab from the top of the page never focuses (before the focus wraps)."""
    controls = dict(page.evaluate(MARK_CONTROLS_JS))
    page.evaluate("() => { document.activeElement?.blur(); window.scrollTo(0, 0); }")
    reached: set[str] = set()
    first = None
    # A date-time field takes one Tab per part (day, month, year, ...), a scrolling table one more: room to spare.
    for _ in range(4 * len(controls) + 60):
        page.keyboard.press("Tab")
        key = page.evaluate("() => document.activeElement?.dataset?.tabKey || ''")
        if key and key == first:
            break  # wrapped round to the first control
        first = first or key or None
        if key:
            reached.add(key)
    return [f"not reached by Tab: {controls[k]}" for k in controls if k not in reached]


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
    invitation_create(project=project, max_uses=5)  # the invitations page lists a link

    found: dict[str, list[str]] = {}

    def check(page, path: str, ready: str | None = None, *, keyboard: bool = False) -> None:
        page.goto(f"{live_server.url}{path}")
        if ready:
            page.wait_for_selector(ready, state="attached", timeout=20_000)
        page.wait_for_timeout(500)  # scripts have drawn the page
        key = f"{path} (as {page.context.signed_in_as})"  # "/" is another page for each role
        found[key] = axe_violations(page)
        if keyboard:
            found[key] += tab_order_misses(page)

    def as_user(username: str):
        context = browser.new_context(
            viewport={"width": 1366, "height": 768}, bypass_csp=True
        )  # to inject axe; the pages keep their CSP
        context.signed_in_as = username
        page = context.new_page()
        login(page, live_server, username, "test-pass-123")
        return context, page

    anonymous = browser.new_context(
        viewport={"width": 1366, "height": 768}, bypass_csp=True
    )  # to inject axe; the pages keep their CSP
    anonymous.signed_in_as = "nobody"
    check(anonymous.new_page(), "/accounts/login/")
    anonymous.close()

    context, page = as_user("pm")
    for path in ("/", f"/projects/{project.pk}/runs/", f"/projects/{project.pk}/history/", "/account/api-tokens/"):
        check(page, path)
    # The PM pages, the gold pool page included: axe, and every control reached by Tab.
    annotator_id = qp.annotators[0].user.pk
    for path in ("/projects/new/", f"/projects/{project.pk}/", f"/projects/{project.pk}/dashboard/",
                 f"/projects/{project.pk}/settings/", f"/projects/{project.pk}/invitations/",
                 f"/projects/{project.pk}/annotators/{annotator_id}/", f"/projects/{project.pk}/upload/",
                 f"/projects/{project.pk}/exports/", f"/projects/{project.pk}/gold/"):  # fmt: skip
        check(page, path, keyboard=True)
        if "/annotators/" in path and os.environ.get("SCREENSHOTS"):  # its 1920x1080 picture for docs/screenshots
            page.set_viewport_size({"width": 1920, "height": 1080})
            page.evaluate("() => { document.activeElement?.blur(); window.scrollTo(0, 0); }")
            page.screenshot(path=str(Path(os.environ["SCREENSHOTS"]) / "pm-annotator-1920x1080.png"))
            page.set_viewport_size({"width": 1366, "height": 768})
    # The gold page with two clips picked (the player shown) and a form sent back with its errors.
    page.goto(f"{live_server.url}/projects/{project.pk}/gold/")
    values = page.eval_on_selector_all("select[name=left] option[value]:not([value=''])", "os => os.map(o => o.value)")
    page.select_option("select[name=left]", values[0])
    page.select_option("select[name=right]", values[1])
    with page.expect_navigation():
        page.click("button:has-text('Add the gold pair')")
    page.wait_for_timeout(500)
    found["gold page with errors"] = axe_violations(page) + tab_order_misses(page)
    assert page.locator(".field-error").count() >= 2, "the missing answer and explanation are said beside their fields"
    context.close()

    context, page = as_user(qp.annotators[0].user.username)
    check(page, "/")
    check(page, f"/projects/{project.pk}/work/")
    check(page, f"/projects/{project.pk}/label/", ready="[data-pair-player]:not([data-state=loading])")
    context.close()

    engineer = make_user("mlops", role=ML_ENGINEER, open_tenancy=False)
    Membership.objects.create(project=project, user=engineer, role=Membership.Role.ML_ENGINEER)
    context, page = as_user("mlops")
    check(page, "/", keyboard=True)  # the ML engineer's home: their projects and the way into the API
    context.close()

    context, page = as_user("newbie")
    check(page, f"/projects/{project.pk}/label/", ready="[data-pair-player][data-state=error]")  # not qualified
    check(page, f"/projects/{project.pk}/qualification/{attempt.pk}/", ready="[data-pair-player]")
    context.close()

    bad = {path: v for path, v in found.items() if v}
    assert not bad, "axe-core found serious or critical violations:\n" + "\n".join(
        f"{path}\n  " + "\n  ".join(v) for path, v in bad.items()
    )
