"""Run settings in a fresh process with a chosen environment (the tests in tests/config/)."""

import os
import secrets
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
#: What the settings read, stripped from the test run's own environment before each subprocess.
SETTINGS_VARS = {
    "DJANGO_SETTINGS_MODULE", "SECRET_KEY", "DEBUG", "DATABASE_URL", "CELERY_BROKER_URL", "CELERY_RESULT_BACKEND",
    "ALLOWED_HOSTS", "CSRF_TRUSTED_ORIGINS", "CLIPWISE_CACHE_URL", "SESSION_ENGINE", "CLIPWISE_MEDIA_ACCEL_PREFIX",
    "SECURE_SSL_REDIRECT", "SECURE_HSTS_SECONDS", "SECURE_HSTS_INCLUDE_SUBDOMAINS", "SECURE_HSTS_PRELOAD",
    "SECURE_REFERRER_POLICY", "CLIPWISE_ANONYMISATION_KEY", "AWS_STORAGE_BUCKET_NAME", "AWS_S3_ENDPOINT_URL",
    "CLIPWISE_MEDIA_PUBLIC_ENDPOINT_URL", "CLIPWISE_TEST_MEDIA_ROOT",
    "DJANGO_ALLOW_ASYNC_UNSAFE",  # set by the browser tests' conftest for the whole run
}  # fmt: skip
GOOD = {
    "DJANGO_SETTINGS_MODULE": "config.settings.production",
    "SECRET_KEY": secrets.token_urlsafe(50),
    "DEBUG": "0",
    "DATABASE_URL": "postgres://clipwise:s3cret@127.0.0.1:5432/clipwise",
    "CELERY_BROKER_URL": "redis://:s3cret@127.0.0.1:6379/0",
    "ALLOWED_HOSTS": "clipwise.example.org",
    "CSRF_TRUSTED_ORIGINS": "https://clipwise.example.org",
}


def run(args: list[str], env: dict[str, str]) -> subprocess.CompletedProcess:
    """Run `python <args>` in a fresh process whose settings read only `env`."""
    base = {k: v for k, v in os.environ.items() if k not in SETTINGS_VARS}
    cmd = [sys.executable, *args]
    return subprocess.run(cmd, cwd=ROOT, env={**base, **env}, capture_output=True, text=True, timeout=180)


def run_python(code: str, env: dict[str, str], *args: str) -> subprocess.CompletedProcess:
    """Run Python code (or manage.py with args when code is empty) in a fresh process whose settings read only `env`."""
    return run(["-c", code] if code else ["manage.py", *args], env)


def env_example() -> dict[str, str]:
    """The values of deploy/clipwise.env.example (comments and commented-out defaults left out)."""
    lines = (ROOT / "deploy" / "clipwise.env.example").read_text().splitlines()
    return dict(line.split("=", 1) for line in lines if line.strip() and not line.startswith("#"))
