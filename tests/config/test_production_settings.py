"""Production settings refuse to start unsafely and say what to set."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
GOOD = {
    "DJANGO_SETTINGS_MODULE": "config.settings.production",
    "SECRET_KEY": "k" * 20 + "9f3a8c7d2e1b0a4f6c5d8e7f",
    "DEBUG": "0",
    "DATABASE_URL": "postgres://clipwise@127.0.0.1:5432/clipwise",
    "CELERY_BROKER_URL": "redis://127.0.0.1:6379/0",
    "ALLOWED_HOSTS": "clipwise.example.org",
}


def _check(env: dict[str, str]) -> subprocess.CompletedProcess:
    base = {k: v for k, v in os.environ.items() if k not in GOOD}
    return subprocess.run(
        [sys.executable, "-c", "import django; django.setup(); from django.conf import settings; print(settings.DEBUG)"],
        cwd=ROOT, env={**base, **env}, capture_output=True, text=True, timeout=120,
    )  # fmt: skip


def test_production_starts_with_real_settings():
    result = _check(GOOD)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.strip() == "False"


@pytest.mark.parametrize(
    "change, message",
    [
        ({"DEBUG": "1"}, "DEBUG must be off in production"),
        ({"SECRET_KEY": ""}, "SECRET_KEY must be set"),
        ({"SECRET_KEY": "short"}, "SECRET_KEY must be set"),
        ({"DATABASE_URL": ""}, "DATABASE_URL must point at PostgreSQL"),
        ({"CELERY_BROKER_URL": ""}, "CELERY_BROKER_URL must point at Redis"),
    ],
    ids=["debug on", "no secret", "weak secret", "no database", "no broker"],
)
def test_production_refuses_unsafe_settings(change, message):
    env = {**GOOD, **change}
    env = {k: v for k, v in env.items() if v != ""}
    result = _check(env)
    assert result.returncode != 0
    assert message in result.stderr
