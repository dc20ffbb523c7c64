"""Shared test set-up: a check that PostgreSQL and Redis are reachable, and a real Celery worker."""

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from urllib.parse import urlsplit

import pytest

from config.celery import ALL_QUEUES
from config.native_libs import preload

preload()  # the suite renders with EGL and trains with PyTorch in one process

ROOT = Path(__file__).resolve().parent.parent


def _reachable(host: str, port: int) -> bool:
    try:
        with socket.create_connection((host, port), timeout=2):
            return True
    except OSError:
        return False


def pytest_sessionstart(session: pytest.Session) -> None:
    """Stop at once, saying which service is missing, when the suite runs on the real services."""
    if not session.config.pluginmanager.hasplugin("django"):
        return
    if os.environ.get("DJANGO_SETTINGS_MODULE", "config.settings.test") != "config.settings.test":
        return
    for name, var, default, hint in (
        ("PostgreSQL", "DATABASE_URL", "postgres://postgres@127.0.0.1:5432/clipwise", "pg_ctlcluster 15 main start"),
        ("Redis", "CELERY_BROKER_URL", "redis://127.0.0.1:6379/15", "redis-server --daemonize yes"),
    ):
        url = urlsplit(os.environ.get(var, default))
        host, port = url.hostname or "127.0.0.1", url.port or (5432 if name == "PostgreSQL" else 6379)
        if not _reachable(host, port):
            pytest.exit(
                f"{name} is not reachable at {host}:{port} ({var}={url.geturl()}). "
                f"Start it (for example `{hint}`) or point {var} at a running one.",
                returncode=3,
            )


def _die_with_parent() -> None:
    """In the worker child: get SIGTERM if the test runner dies, so no stray worker steals tasks later."""
    import ctypes

    PR_SET_PDEATHSIG = 1
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


@pytest.fixture(scope="session")
def celery_worker(django_db_setup, django_db_blocker):
    """A real Celery worker process on every queue, connected to the test database.

    Tests that use it must be transactional (``django_db(transaction=True)``) so the
    worker sees their rows.
    """
    from django.conf import settings

    from config.celery import app

    db = settings.DATABASES["default"]
    url = f"postgres://{db['USER']}@{db['HOST'] or '127.0.0.1'}:{db['PORT'] or 5432}/{db['NAME']}"
    env = {
        **os.environ,
        "DJANGO_SETTINGS_MODULE": "config.settings.test",
        "DATABASE_URL": url,
        "CELERY_BROKER_URL": settings.CELERY_BROKER_URL,
        "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
        "CLIPWISE_RENDER_MAX_ATTEMPTS": str(settings.CLIPWISE_RENDER_MAX_ATTEMPTS),
    }
    if os.environ.get("CLIPWISE_TEST_WORKER_MEDIA_ROOT"):  # tests/distributed.py: no disk shared with this process
        env["CLIPWISE_TEST_MEDIA_ROOT"] = os.environ["CLIPWISE_TEST_WORKER_MEDIA_ROOT"]
    app.control.purge()
    log_path = ROOT / "var" / f"test-worker-{os.getpid()}.log"
    log_path.parent.mkdir(parents=True, exist_ok=True)
    log = open(log_path, "wb")  # noqa: SIM115
    proc = subprocess.Popen(
        [sys.executable, "-m", "celery", "-A", "config", "worker", "-Q", ",".join(ALL_QUEUES),
         "-c", "2", "--loglevel", "INFO", "-n", f"test-{os.getpid()}@%h", "--without-mingle", "--without-gossip"],
        cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True, preexec_fn=_die_with_parent,
    )  # fmt: skip
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"The Celery worker exited at start; see {log_path}:\n{log_path.read_text()[-3000:]}")
        if app.control.ping(timeout=0.5, destination=[f"test-{os.getpid()}@{socket.gethostname()}"]):
            break
    else:
        proc.kill()
        raise RuntimeError(f"The Celery worker did not answer within 60 s; see {log_path}")
    yield proc
    os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
    log.close()


@pytest.fixture(scope="module")
def own_redis(django_db_setup):
    """A Redis of our own as the broker, and this process's Celery app publishing to it (put back afterwards).

    For tests that stop the broker (tests/faults/) or whose workers must take no other test's tasks
    (tests/storage/); the suite's own worker never sees these messages.
    """
    from django.conf import settings
    from own_services import OwnRedis, free_port, point_app_at

    redis = OwnRedis(free_port())
    redis.start()
    point_app_at(redis.url)
    yield redis
    redis.stop()
    point_app_at(settings.CELERY_BROKER_URL)


@pytest.fixture(autouse=True)
def _drain_worker_after_test(request):
    """After a test that used the worker: drop its queued, scheduled and running leftovers.

    Transactional tests flush the database between tests; a task of one test still
    running during the next would see (and lock) rows that are not its own.
    """
    yield
    if "celery_worker" not in request.fixturenames:
        return
    from config.celery import app

    app.control.purge()
    inspect = app.control.inspect(timeout=1.0)
    for tasks in (inspect.scheduled() or {}).values():
        for entry in tasks:
            app.control.revoke(entry["request"]["id"])
    for tasks in (inspect.reserved() or {}).values():
        for entry in tasks:
            app.control.revoke(entry["id"])
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        active = inspect.active() or {}
        if not any(active.values()):
            break
        time.sleep(0.3)


def pytest_collection_modifyitems(session, config, items) -> None:
    """Run tests/storage/, then tests/faults/ last: they point this process's Celery app at a Redis of their
    own (tests/own_services.py ``point_app_at``), stop it and kill workers; whatever they leave behind (the
    kombu pool leak was one) then cannot reach the tests that need the suite's worker."""
    worker = pytest.mark.worker
    for item in items:  # what tests/distributed.py selects: every test that uses the suite's worker
        if "celery_worker" in getattr(item, "fixturenames", ()) and not item.get_closest_marker("worker"):
            item.add_marker(worker)
    faults = [item for item in items if "/tests/faults/" in str(item.path)]
    # tests/storage/ and the other users of own_redis point this process's Celery app at a Redis of their own
    # too (then back): after the rest, before the faults.
    own_broker = [
        item for item in items
        if item not in faults and ("/tests/storage/" in str(item.path) or "own_redis" in getattr(item, "fixturenames", ()))
    ]  # fmt: skip
    if faults or own_broker:
        items[:] = [item for item in items if item not in faults and item not in own_broker] + own_broker + faults
