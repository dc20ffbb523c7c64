"""Fault fixtures: our own Redis as the broker (to stop and start), and workers we can kill with SIGKILL.

The machine's Redis (the suite's broker and cache) is never stopped: these tests start their own
redis-server on a free port, point this process's Celery app at it, and start workers (with beat,
so the outbox sweeps run) on it with short claim expiries.
"""

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from own_services import OwnRedis

ROOT = Path(__file__).resolve().parent.parent.parent

#: Short expiries and sweeps, so a fault heals in seconds (production: docs/OPERATIONS.md).
FAULT_ENV = {
    "CLIPWISE_OUTBOX_SWEEP_S": "1",
    "CLIPWISE_OUTBOX_REPUBLISH_AFTER_S": "2",
    "CLIPWISE_RENDER_CLAIM_EXPIRY_S": "4",
    "CLIPWISE_EXPORT_CLAIM_EXPIRY_S": "4",
    "CLIPWISE_RUN_CLAIM_EXPIRY_S": "4",
    "CLIPWISE_HEARTBEAT_S": "1",
}


class Workers:
    """Start workers (with beat) on our Redis, each in its own process group; kill them with SIGKILL."""

    def __init__(self, redis: OwnRedis, tmp: Path) -> None:
        self.redis = redis
        self.tmp = tmp
        self.procs: list[subprocess.Popen] = []

    def start(self) -> subprocess.Popen:
        from django.conf import settings

        from config.celery import app

        db = settings.DATABASES["default"]
        n = len(self.procs)
        name = f"fault{n}-{os.getpid()}"
        env = {
            **os.environ,
            **FAULT_ENV,
            "DJANGO_SETTINGS_MODULE": "config.settings.test",
            "DATABASE_URL": f"postgres://{db['USER']}@{db['HOST'] or '127.0.0.1'}:{db['PORT'] or 5432}/{db['NAME']}",
            "CELERY_BROKER_URL": self.redis.url,
            "CELERY_RESULT_BACKEND": "",
            "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
            "CLIPWISE_TRAIN_THREADS": "1",
        }
        log = open(self.tmp / f"{name}.log", "wb")  # noqa: SIM115
        proc = subprocess.Popen(
            [sys.executable, "-m", "celery", "-A", "config", "worker", "-B", "-s", str(self.tmp / f"beat-{n}"),
             "-Q", "default,render,train", "-c", "2", "--loglevel", "INFO", "-n", f"{name}@%h",
             "--without-mingle", "--without-gossip"],
            cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
        )  # fmt: skip
        self.procs.append(proc)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if proc.poll() is not None:
                raise RuntimeError(f"the worker exited at start:\n{(self.tmp / f'{name}.log').read_text()[-3000:]}")
            if app.control.ping(timeout=0.5, destination=[f"{name}@{socket.gethostname()}"]):
                return proc
        raise RuntimeError(f"the worker did not answer within 60 s:\n{(self.tmp / f'{name}.log').read_text()[-3000:]}")

    def kill(self, proc: subprocess.Popen) -> None:
        """SIGKILL the worker's whole process group (main process, pool children, beat)."""
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)

    def logs(self) -> str:
        """The end of each worker's log, after asking the live ones for their threads' stacks.

        Celery's workers dump every thread's stack to their log on SIGUSR1: a worker that hangs
        shows where.
        """
        live = [proc for proc in self.procs if proc.poll() is None]
        for proc in live:
            os.kill(proc.pid, signal.SIGUSR1)
        if live:
            time.sleep(1.0)
        return "\n".join(p.read_text()[-12000:] for p in sorted(self.tmp.glob("*.log")))

    def stop_all(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)
                try:
                    proc.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)


@pytest.fixture
def workers(own_redis, tmp_path, settings):
    """Start and kill workers on our Redis; the test process uses the same short expiries."""
    for key, value in FAULT_ENV.items():
        setattr(settings, key, int(value))
    pool = Workers(own_redis, tmp_path)
    yield pool
    pool.stop_all()
    if own_redis.proc is None:  # a test that stopped it
        own_redis.start()
    subprocess.run(["redis-cli", "-p", str(own_redis.port), "flushall"], capture_output=True, check=False)
