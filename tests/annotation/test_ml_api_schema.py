"""The OpenAPI schema: valid, documented errors everywhere, and docs/openapi.yaml equal to a fresh generation."""

from pathlib import Path

import pytest
import yaml
from django.core.management import call_command
from django.test import Client

ROOT = Path(__file__).resolve().parents[2]
COMMITTED = ROOT / "docs" / "openapi.yaml"


@pytest.fixture(scope="module")
def fresh(tmp_path_factory) -> str:
    out = tmp_path_factory.mktemp("schema") / "openapi.yaml"
    call_command("spectacular", "--validate", "--fail-on-warn", "--file", str(out))  # raises on an invalid schema
    return out.read_text()


def test_committed_schema_is_current(fresh):
    assert COMMITTED.read_text() == fresh, "docs/openapi.yaml is stale: run `make schema` and commit it"


def test_every_ml_operation_documents_its_errors(fresh):
    schema = yaml.safe_load(fresh)
    ml_tags = {"projects", "trajectories", "segments", "labels", "datasets", "runs"}
    checked = 0
    for path, item in schema["paths"].items():
        for method, op in item.items():
            if not set(op.get("tags", [])) & ml_tags:
                continue
            checked += 1
            codes = set(op["responses"])
            assert {"401", "403", "429"} <= codes, (method, path, codes)
            if "{" in path:
                assert "404" in codes, (method, path)
            if "302" in codes:  # a download's presigned redirect (object storage) carries no body
                assert "content" not in op["responses"]["302"], (method, path)
            for code in codes - {"200", "201", "202", "302"}:
                body = op["responses"][code]["content"]["application/json"]["schema"]
                assert body == {"$ref": "#/components/schemas/ApiError"}, (method, path, code)
            assert {"tokenAuth": []} in op["security"], (method, path)
    assert checked >= 15
    error = schema["components"]["schemas"]["ApiError"]
    assert set(error["properties"]) == {"detail", "code", "field", "quota"}  # quota: code quota_exceeded only
    assert set(error["required"]) == {"detail", "code"}


@pytest.mark.django_db
def test_schema_and_docs_are_for_staff_pms_and_ml_engineers_only():
    from annotation.access.roles import ANNOTATOR, ML_ENGINEER
    from annotation.access.tokens import token_create

    from factories import make_user

    assert Client().get("/api/v1/schema").status_code == 401
    for page in ("/api/v1/docs", "/api/v1/redoc"):
        assert Client().get(page)["Location"].startswith("/accounts/login/")
    annotator = Client()
    annotator.force_login(make_user("schema-annotator", role=ANNOTATOR))
    assert [annotator.get(p).status_code for p in ("/api/v1/schema", "/api/v1/docs", "/api/v1/redoc")] == [403] * 3
    _, secret = token_create(user=make_user("schema-ml", role=ML_ENGINEER), name="schema")
    assert Client(HTTP_AUTHORIZATION=f"Token {secret}").get("/api/v1/schema").status_code == 200


@pytest.mark.django_db
def test_schema_and_docs_are_served_without_a_cdn():
    from factories import make_user

    client = Client()
    client.force_login(make_user("schema-reader", is_staff=True))
    r = client.get("/api/v1/schema")
    assert r.status_code == 200 and b"openapi: 3" in r.content
    docs = client.get("/api/v1/docs")
    assert docs.status_code == 200
    html = docs.content.decode()
    assert "/static/drf_spectacular_sidecar/swagger-ui-dist/" in html and "cdn" not in html.lower()
    redoc = client.get("/api/v1/redoc").content.decode()
    assert "/static/drf_spectacular_sidecar/redoc/" in redoc
    from django.contrib.staticfiles import finders

    for asset in (
        "swagger-ui-dist/swagger-ui-bundle.js",
        "swagger-ui-dist/swagger-ui.css",
        "redoc/bundles/redoc.standalone.js",
    ):
        assert finders.find(f"drf_spectacular_sidecar/{asset}"), asset  # vendored, served by whitenoise/staticfiles
