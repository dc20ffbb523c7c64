"""Schemathesis against the live ML API with a read token: a bounded run that must find no server error (5xx)."""

import subprocess
import sys
from pathlib import Path

import pytest
from django.test import override_settings

from annotation.access.roles import ANNOTATOR, ML_ENGINEER
from annotation.access.tokens import token_create
from annotation.datasets.exports import export_build, export_create
from annotation.datasets.filters import DatasetFilters
from annotation.models import Choice

from factories import make_judged_pairs, make_project, make_ready_segments, make_user

ML_TAGS = ("projects", "trajectories", "segments", "labels", "datasets", "runs")


@pytest.mark.slow
@pytest.mark.django_db(transaction=True)
def test_schemathesis_finds_no_server_error(live_server, tmp_path):
    project = make_project()
    segments = make_ready_segments(project, 6)
    annotators = [make_user(f"fz{i}", role=ANNOTATOR) for i in range(3)]
    make_judged_pairs(project, segments, [[(a, Choice.A) for a in annotators]] * 3)
    export_build(export_id=export_create(project=project, user=None, filters=DatasetFilters()).pk)
    _, secret = token_create(user=make_user("fuzzer", role=ML_ENGINEER), name="schemathesis")
    command = [
        str(Path(sys.executable).with_name("schemathesis")), "run", f"{live_server.url}/api/v1/schema",
        "--url", live_server.url, "-H", f"Authorization: Token {secret}",
        "--checks", "not_a_server_error", "--max-examples", "8", "--seed", "2017", "--workers", "1",
        "--no-shrink", "--request-timeout", "20", "--phases", "examples,coverage,fuzzing",
        "--include-tag-regex", f"^({'|'.join(ML_TAGS)})$",
        "--report", "junit", "--report-dir", str(tmp_path),
    ]  # fmt: skip
    with override_settings(CLIPWISE_API_TOKEN_RATE="100000/minute"):
        run = subprocess.run(command, capture_output=True, text=True, timeout=420)
    output = run.stdout + run.stderr
    assert run.returncode == 0, output[-6000:]
    assert "No issues found" in output or "passed" in output, output[-3000:]
