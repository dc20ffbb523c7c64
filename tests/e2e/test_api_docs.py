"""The API reference pages (Redoc and Swagger UI) load everything from the site itself: no font or script from outside."""

from urllib.parse import urlsplit

import pytest

from annotation.access.roles import ML_ENGINEER

from e2e_helpers import login
from factories import make_user

pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.browser]


@pytest.mark.parametrize(
    ("path", "drawn"), [("/api/v1/redoc", "[role=menuitem], .menu-content"), ("/api/v1/docs", ".opblock")]
)
def test_the_api_docs_request_nothing_outside_the_site(live_server, page, path, drawn):
    make_user("docs-reader", role=ML_ENGINEER, password="test-pass-123")
    login(page, live_server, "docs-reader", "test-pass-123")  # the reference is for PMs and ML engineers
    requested: list[str] = []
    page.on("request", lambda r: requested.append(r.url))
    page.goto(f"{live_server.url}{path}")
    page.wait_for_selector(drawn, timeout=30_000)  # the docs drew from the schema
    page.wait_for_load_state("networkidle")
    ours = urlsplit(live_server.url).netloc
    outside = [u for u in requested if urlsplit(u).scheme in ("http", "https") and urlsplit(u).netloc != ours]
    assert not outside, f"{path} requested {outside}"
    assert any("/api/v1/schema" in u for u in requested)
