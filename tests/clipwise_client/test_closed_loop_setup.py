"""The closed loop's project (examples/closed_loop.py, bench/closed_loop.py): its token reaches its project.

Regression: after projects became tenants (issue 16) the loop's ML engineer was in the ML engineer
group but on no project, so the agent's first call (the project's segment spec) answered 404 and
bench/closed_loop.py's online arms stopped at their first step.
"""

import pytest
from django.test import Client

from factories import closed_loop_service

pytestmark = pytest.mark.django_db


def test_the_loops_token_reads_its_project_and_no_other():
    from annotation.models import Project

    project_id, secret, synthetic = closed_loop_service().setup("HalfCheetah-v5", 2, "oracle", {})
    api = Client(HTTP_AUTHORIZATION=f"Token {secret}")
    spec = api.get(f"/api/v1/projects/{project_id}")
    assert spec.status_code == 200, spec.content[:300]
    assert spec.json()["spec"]["segment_steps"] > 0  # what ClipwiseUploadCallback reads first
    assert len(synthetic) == 2
    other = Project.objects.create(name="Not the loop's", environment="HalfCheetah-v5")
    assert api.get(f"/api/v1/projects/{other.pk}").status_code == 404
