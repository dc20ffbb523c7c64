"""The development server (`make demo`, the benchmarks' service) does not leave database connections open.

Found running two bench/closed_loop.py loops on PostgreSQL: Django's development server runs each
request in a new thread and never closes that thread's connection, so with persistent connections
every request left one idle until garbage collection, and after 45 minutes PostgreSQL refused new
clients ("too many clients already"): uploads and the reward follower's polls got 500s.
"""

import os
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
from django.db import connection

from annotation.access.roles import ML_ENGINEER
from annotation.access.tokens import token_create

from factories import make_project, make_user

ROOT = Path(__file__).resolve().parent.parent

pytestmark = [pytest.mark.slow, pytest.mark.django_db(transaction=True)]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _other_connections() -> int:
    with connection.cursor() as cursor:
        cursor.execute(
            "SELECT count(*) FROM pg_stat_activity WHERE datname = current_database() AND pid <> pg_backend_pid()"
        )
        return cursor.fetchone()[0]


def test_dev_server_closes_each_requests_database_connection(tmp_path):
    if connection.vendor != "postgresql":
        pytest.skip("counts PostgreSQL's backends")
    user = make_user("dev-server-mle", role=ML_ENGINEER)
    make_project()
    _, secret = token_create(user=user, name="dev server", can_read=True, can_write=False)
    db = connection.settings_dict
    url = f"postgres://{db['USER']}@{db['HOST'] or '127.0.0.1'}:{db['PORT'] or 5432}/{db['NAME']}"
    env = {**os.environ, "DJANGO_SETTINGS_MODULE": "config.settings.dev", "DATABASE_URL": url}
    env.update(CLIPWISE_VAR_DIR=str(tmp_path), CELERY_BROKER_URL="memory://")
    port = _free_port()
    server = subprocess.Popen(
        [sys.executable, "manage.py", "runserver", f"127.0.0.1:{port}", "--noreload", "--skip-checks"],
        cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        request = urllib.request.Request(
            f"http://127.0.0.1:{port}/api/v1/projects", headers={"Authorization": f"Bearer {secret}"}
        )
        for _ in range(100):
            try:
                urllib.request.urlopen(request, timeout=5).read()
                break
            except OSError:
                time.sleep(0.2)
        for _ in range(10):
            with urllib.request.urlopen(request, timeout=10) as response:
                assert response.status == 200
        deadline = time.monotonic() + 5
        while _other_connections() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert _other_connections() == 0, "the development server kept database connections open after its requests"
    finally:
        server.terminate()
        server.wait(timeout=30)
