"""A project manager runs a project in real Chromium without the admin: creates and edits it, pauses it, manages invitations."""

import os
from pathlib import Path

import pytest
from django.core import mail

from annotation.access.roles import PROJECT_MANAGER
from annotation.models import Invitation, Membership, Project

from e2e_helpers import login
from factories import make_project, make_user

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.browser, pytest.mark.slow]

SCREENSHOTS = Path(os.environ.get("SCREENSHOTS", Path(__file__).resolve().parents[2] / "test-artifacts"))


def shot(page, name: str) -> None:
    """A 1366x768 screenshot of the page as the PM sees it."""
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    page.set_viewport_size({"width": 1366, "height": 768})
    page.screenshot(path=str(SCREENSHOTS / f"{name}.png"))


def test_a_pm_creates_a_project_sees_errors_beside_the_fields_edits_it_and_pauses_it(live_server, page):
    make_user("pm", role=PROJECT_MANAGER)
    login(page, live_server, "pm", "test-pass-123")

    with page.expect_navigation():
        page.click("a:has-text('New project')")
    page.fill("[name=name]", "Hopper: hop far")
    page.fill("[name=criterion]", "hops forward further without falling")
    page.fill("[name=instructions]", "Pick the **steadier** hop.\n\n- falling is bad")
    # The preview shows the Markdown as annotators will see it, while the PM types.
    page.wait_for_selector("[data-markdown-preview] strong:has-text('steadier')")
    assert page.locator("[data-markdown-preview] li").inner_text() == "falling is bad"
    page.fill("[name=votes_per_pair]", "0")
    page.fill("[name=honeypot_rate]", "1.5")
    page.fill("[name=currency]", "E1")
    with page.expect_navigation():
        page.click("button:has-text('Create the project')")
    # Nothing is created; each problem is said beside its field, and what was typed is kept.
    assert not Project.objects.filter(name="Hopper: hop far").exists()
    assert "greater than or equal to 1" in page.locator("[data-field=votes_per_pair] .field-error").inner_text()
    assert "less than or equal to 1" in page.locator("[data-field=honeypot_rate] .field-error").inner_text()
    assert "three-letter code" in page.locator("[data-field=currency] .field-error").inner_text()
    assert page.locator(".field-error").count() == 3
    assert page.input_value("[name=criterion]") == "hops forward further without falling"
    assert page.locator("[data-markdown-preview] strong").inner_text() == "steadier"
    shot(page, "pm_project_new_errors")
    page.fill("[name=votes_per_pair]", "3")
    page.fill("[name=honeypot_rate]", "0.1")
    page.fill("[name=currency]", "eur")
    page.fill("[name=price_per_comparison]", "0.08")
    page.select_option("[name=environment]", "Hopper-v5")
    with page.expect_navigation():
        page.click("button:has-text('Create the project')")
    project = Project.objects.get(name="Hopper: hop far")
    assert (project.environment, project.currency, str(project.price_per_comparison)) == ("Hopper-v5", "EUR", "0.0800")
    assert "is created" in page.locator(".messages").inner_text()
    assert "hops forward further without falling" in page.locator(".criterion").inner_text()

    # Edit: the form shows what is stored; a change is saved and shown again.
    with page.expect_navigation():
        page.click(".pm-nav a:has-text('Settings')")
    assert page.input_value("[name=votes_per_pair]") == "3"
    assert page.locator("[name=environment]").count() == 0, "the environment is fixed once clips exist"
    page.fill("[name=votes_per_pair]", "7")
    page.fill("[name=lease_minutes]", "9")
    shot(page, "pm_project_settings")
    with page.expect_navigation():
        page.click("button:has-text('Save settings')")
    assert "Settings saved" in page.locator(".messages").inner_text()
    assert page.input_value("[name=votes_per_pair]") == "7"
    project.refresh_from_db()
    assert (project.votes_per_pair, project.max_votes_per_pair, project.lease_minutes) == (7, 7, 9)

    # Pause and resume.
    with page.expect_navigation():
        page.click("button:has-text('Pause the project')")
    assert "is paused" in page.locator(".messages").inner_text()
    assert page.locator("[data-project-status]").inner_text() == "Paused"
    assert Project.objects.get(pk=project.pk).status == Project.Status.PAUSED
    with page.expect_navigation():
        page.click("button:has-text('Resume the project')")
    assert page.locator("[data-project-status]").inner_text() == "Active"


def test_a_pm_makes_a_link_with_a_capacity_copies_it_revokes_it_and_mails_invitations(live_server, page, browser):
    make_user("pm", role=PROJECT_MANAGER)
    project = make_project(name="Cheetah: run", criterion="runs forward faster")
    page.context.grant_permissions(["clipboard-read", "clipboard-write"], origin=live_server.url)
    login(page, live_server, "pm", "test-pass-123")
    page.goto(f"{live_server.url}/projects/{project.pk}/invitations/")
    assert "No links yet" in page.inner_text("main")

    page.fill("[name=max_uses]", "0")
    with page.expect_navigation():
        page.click("button:has-text('Make the link')")
    assert "at least 1" in page.locator("[data-field=max_uses] .field-error").inner_text()
    page.fill("[name=max_uses]", "2")
    page.fill("[name=expires_at]", "2099-01-31T12:00")
    with page.expect_navigation():
        page.click("button:has-text('Make the link')")
    invitation = Invitation.objects.get(project=project)
    row = page.locator(f"[data-invitation='{invitation.pk}']")
    link = row.locator("[data-link]").input_value()
    assert link == f"{live_server.url}/join/{invitation.token}/", "the full address, ready to send"
    assert row.locator("[data-col=uses]").inner_text() == "0 / 2"
    assert "2099-01-31 12:00" in row.inner_text()
    row.locator("button[data-copy]").click()
    page.wait_for_selector(f"[data-invitation='{invitation.pk}'] button[data-copy]:has-text('Copied')")
    assert page.evaluate("() => navigator.clipboard.readText()") == link
    shot(page, "pm_invitations")

    # Someone joins with it; the table counts them.
    visitor = browser.new_context()
    other = visitor.new_page()
    other.goto(link)
    other.fill("input[name=username]", "joiner")
    other.fill("input[name=password]", "a-long-pass-phrase")
    other.fill("input[name=password2]", "a-long-pass-phrase")
    with other.expect_navigation():
        other.click("button[type=submit]")
    assert Membership.objects.filter(project=project, user__username="joiner").exists()
    page.reload()
    assert row.locator("[data-col=uses]").inner_text() == "1 / 2"

    # Revoked: the table says so, and the link no longer lets anyone in.
    with page.expect_navigation():
        row.locator("button:has-text('Revoke')").click()
    assert row.locator("[data-col=state]").inner_text() == "revoked"
    visitor.clear_cookies()
    other.goto(link)
    assert "withdrawn" in other.inner_text("main")
    visitor.close()

    # Mail single-use links to a list of addresses (Django's mail backend: the console in the demo).
    page.fill("[name=emails]", "ada@example.org, not-an-address")
    with page.expect_navigation():
        page.click("button:has-text('Send the invitations')")
    assert "not an email address" in page.locator("[data-field=emails] .field-error").inner_text()
    assert len(mail.outbox) == 0
    page.fill("[name=emails]", "ada@example.org\nbo@example.org")
    with page.expect_navigation():
        page.click("button:has-text('Send the invitations')")
    assert "Sent 2 invitations" in page.locator(".messages").inner_text()
    assert sorted(m.to[0] for m in mail.outbox) == ["ada@example.org", "bo@example.org"]
    for message in mail.outbox:
        invitation = Invitation.objects.get(project=project, email=message.to[0])
        assert f"{live_server.url}/join/{invitation.token}/" in message.body
        assert invitation.max_uses == 1
        assert "runs forward faster" in message.body
    assert page.locator("[data-invitation]").count() == 3
