"""The API tokens page in Chromium: a reload never makes a second token, the secret copies, revoking asks first."""

import pytest

from annotation.access.roles import ML_ENGINEER
from annotation.models import ApiToken

from e2e_helpers import login
from factories import make_user

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.browser]


def test_a_new_token_is_shown_once_copied_and_revoked_only_after_a_confirmation(browser, live_server):
    context = browser.new_context(viewport={"width": 1280, "height": 900})
    context.grant_permissions(["clipboard-read", "clipboard-write"], origin=live_server.url)
    page = context.new_page()
    user = make_user("mle", role=ML_ENGINEER)
    login(page, live_server, "mle", "test-pass-123")
    page.goto(f"{live_server.url}/account/api-tokens/")
    page.fill("#token-name", "cluster")
    with page.expect_navigation():
        page.click("button:has-text('Create token')")
    secret = page.input_value("#token-secret")
    assert secret.startswith("cw_")
    page.click("[data-copy]")
    page.wait_for_function("() => document.querySelector('[data-copy-status]').textContent === 'Copied.'")
    assert page.evaluate("() => navigator.clipboard.readText()") == secret

    page.reload()  # after post/redirect/get a reload is a plain GET
    assert ApiToken.objects.filter(user=user).count() == 1
    assert page.locator("#token-secret").count() == 0 and secret not in page.content()

    questions = []
    page.once("dialog", lambda d: (questions.append(d.message), d.dismiss()))
    page.click("button[aria-label='Revoke token cluster']")
    page.wait_for_timeout(300)
    assert questions and "cannot be undone" in questions[0]
    assert not ApiToken.objects.get(user=user).is_revoked  # said no: nothing happened
    page.once("dialog", lambda d: d.accept())
    with page.expect_navigation():
        page.click("button[aria-label='Revoke token cluster']")
    assert ApiToken.objects.get(user=user).is_revoked
    assert "revoked" in page.inner_text("table")
    context.close()


def test_a_token_limited_to_one_project_is_made_by_ticking_it_and_listed_with_it(browser, live_server):
    import os

    from factories import make_project

    user = make_user("mle2", role=ML_ENGINEER)
    alpha, bravo = make_project(name="Cheetah sprint"), make_project(name="Hopper balance")  # they join these two
    make_project(name="Someone else's", open_tenancy=False)  # and not this one
    context = browser.new_context(viewport={"width": 1366, "height": 768})
    page = context.new_page()
    login(page, live_server, "mle2", "test-pass-123")
    page.goto(f"{live_server.url}/account/api-tokens/")
    boxes = page.locator(".token-projects label")
    assert boxes.all_inner_texts() == ["Cheetah sprint", "Hopper balance"]  # only the projects they are on
    page.fill("#token-name", "sprint only")
    page.check(f"input[name=projects][value='{alpha.pk}']")
    with page.expect_navigation():
        page.click("button:has-text('Create token')")
    token = ApiToken.objects.get(user=user)
    assert list(token.projects.values_list("name", flat=True)) == ["Cheetah sprint"]
    row = page.locator("tr", has_text="sprint only")
    assert "Cheetah sprint" in row.inner_text() and "Hopper balance" not in row.inner_text()
    if os.environ.get("CLIPWISE_SHOTS"):
        page.screenshot(path=f"{os.environ['CLIPWISE_SHOTS']}/api-tokens-projects.png", full_page=True)
    assert bravo.pk
    context.close()
