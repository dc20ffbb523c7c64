"""Servers a test starts for itself (a Redis broker, an S3-compatible object store), pointing Celery at them, and signing in to them.

The machine's Redis and PostgreSQL are shared and never stopped; a test that must own its broker
(to stop it, or so that no other worker takes its messages) starts a redis-server of its own on a
free port. moto's standalone server (``moto_server``, from moto[server]) speaks the S3 API over
HTTP: real signatures, real presigned URLs, real uploads, kept in the server's memory.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for_port(port: int, *, what: str, proc: subprocess.Popen | None = None, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"{what} on port {port} exited at start (status {proc.returncode})")
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return
        except OSError:
            time.sleep(0.05)
    raise RuntimeError(f"{what} on port {port} did not start within {timeout:.0f} s")


class OwnRedis:
    """A redis-server of our own (no persistence), stopped and started by the test."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.url = f"redis://127.0.0.1:{port}/0"
        self.proc: subprocess.Popen | None = None

    def start(self) -> None:
        self.proc = subprocess.Popen(
            ["redis-server", "--port", str(self.port), "--bind", "127.0.0.1", "--save", "", "--appendonly", "no"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
        )  # fmt: skip
        _wait_for_port(self.port, what="our redis-server", proc=self.proc, timeout=10)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)
        self.proc = None


class OwnRabbitVhost:
    """A virtual host of our own on the machine's RabbitMQ (guest/guest on 127.0.0.1:5672), deleted afterwards.

    RabbitMQ runs on this machine kind beside Redis; a vhost keeps this module's queues (default,
    render, train, quality) apart from anyone else's, and deleting it drops whatever was left in them.
    """

    def __init__(self) -> None:
        self.name = f"clipwise-test-{os.getpid()}"
        self.url = f"amqp://guest:guest@127.0.0.1:5672/{self.name}"

    def _ctl(self, *args: str) -> None:
        subprocess.run(["rabbitmqctl", "-q", *args], check=True, capture_output=True, timeout=60)

    def start(self) -> None:
        _wait_for_port(5672, what="RabbitMQ on 127.0.0.1:5672", timeout=10)
        self._ctl("add_vhost", self.name)
        self._ctl("set_permissions", "-p", self.name, "guest", ".*", ".*", ".*")

    def queues(self) -> set[str]:
        """The queues declared on the vhost so far (workers declare the queues they consume)."""
        out = subprocess.run(["rabbitmqctl", "-q", "list_queues", "-p", self.name, "name"], check=True,
                             capture_output=True, text=True, timeout=60).stdout  # fmt: skip
        return {line.strip() for line in out.splitlines()[1:] if line.strip()}

    def stop(self) -> None:
        self._ctl("delete_vhost", self.name)


def point_app_at(url: str) -> None:
    """Make this process's Celery app publish to url (drops its pooled connections).

    Kombu keeps connection and producer pools in a process-wide registry keyed by the broker URL:
    closing only the app's pool left a closed pool there, which the app got back when pointed at
    the suite's broker again ("Acquire on closed pool": every later publish went to the outbox and
    the suite's worker received nothing). ``kombu.pools.reset()`` closes and forgets them all.
    """
    from kombu import pools

    from config.celery import app

    os.environ["CELERY_BROKER_URL"] = url  # Celery reads the variable before its settings
    app.conf.broker_url = url
    pools.reset()
    app._pool = None
    if "amqp" in app.__dict__:  # created on first publish
        app.__dict__["amqp"]._producer_pool = None


class MotoS3:
    """moto's standalone S3-compatible server on a free port, with one private bucket.

    ``env`` is what a Clipwise process needs to use it as its media storage
    (config.settings.base reads AWS_STORAGE_BUCKET_NAME and the rest).
    """

    BUCKET = "clipwise-test-media"

    def __init__(self) -> None:
        self.port = free_port()
        self.endpoint = f"http://127.0.0.1:{self.port}"
        self.proc: subprocess.Popen | None = None
        self.env = {
            "AWS_STORAGE_BUCKET_NAME": self.BUCKET,
            "AWS_S3_ENDPOINT_URL": self.endpoint,
            "AWS_S3_REGION_NAME": "us-east-1",
            "AWS_S3_ADDRESSING_STYLE": "path",
            "AWS_ACCESS_KEY_ID": "clipwise-test",
            "AWS_SECRET_ACCESS_KEY": "clipwise-test-secret",
        }

    def start(self) -> None:
        exe = shutil.which("moto_server", path=str(Path(sys.executable).parent)) or shutil.which("moto_server")
        if exe is None:
            raise RuntimeError("moto_server is not installed: pip install 'moto[server]' (requirements.lock)")
        self.proc = subprocess.Popen(
            [exe, "-H", "127.0.0.1", "-p", str(self.port)],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
        )  # fmt: skip
        _wait_for_port(self.port, what="moto_server", proc=self.proc)
        self.client().create_bucket(Bucket=self.BUCKET)

    def client(self):
        """A boto3 S3 client on the server (to look behind Clipwise's back)."""
        import boto3

        return boto3.client(
            "s3",
            endpoint_url=self.endpoint,
            region_name=self.env["AWS_S3_REGION_NAME"],
            aws_access_key_id=self.env["AWS_ACCESS_KEY_ID"],
            aws_secret_access_key=self.env["AWS_SECRET_ACCESS_KEY"],
        )

    def keys(self, prefix: str = "") -> list[str]:
        """Every object name in the bucket under prefix."""
        pages = self.client().get_paginator("list_objects_v2").paginate(Bucket=self.BUCKET, Prefix=prefix)
        return [obj["Key"] for page in pages for obj in page.get("Contents", [])]

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        self.proc = None


def signed_in_http(user):
    """A requests session signed in as user on any web process of the test database (session cookie and CSRF)."""
    import requests
    from django.conf import settings
    from django.test import Client

    client = Client()
    client.force_login(user)
    http = requests.Session()
    http.cookies.set(settings.SESSION_COOKIE_NAME, client.cookies[settings.SESSION_COOKIE_NAME].value)
    http.cookies.set(settings.CSRF_COOKIE_NAME, "x" * 32)
    http.headers.update({"X-CSRFToken": "x" * 32})
    return http
