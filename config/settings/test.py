"""Test settings: PostgreSQL and Redis from the environment, defaulting to 127.0.0.1; a fixed test key."""

import os
from pathlib import Path

os.environ.setdefault("DATABASE_URL", "postgres://postgres@127.0.0.1:5432/clipwise")
os.environ.setdefault("CELERY_BROKER_URL", "redis://127.0.0.1:6379/15")
os.environ.setdefault("CELERY_RESULT_BACKEND", os.environ["CELERY_BROKER_URL"])

from config.settings.base import *  # noqa: E402,F403
from config.settings.base import VAR_DIR, env_bool, env_list  # noqa: E402

DEBUG = env_bool("DEBUG", False)
SECRET_KEY = os.environ.get("SECRET_KEY") or "clipwise-insecure-test-key-never-use-in-production"
CLIPWISE_ANONYMISATION_KEY = os.environ.get("CLIPWISE_ANONYMISATION_KEY") or SECRET_KEY
# The test client's "testserver" and the live server's host are added by Django and pytest-django.
ALLOWED_HOSTS = env_list("ALLOWED_HOSTS", ["127.0.0.1", "localhost"])

PASSWORD_HASHERS = ["django.contrib.auth.hashers.MD5PasswordHasher"]
#: A process a test starts as another host gets an empty directory of its own (tests/storage/).
MEDIA_ROOT = Path(os.environ.get("CLIPWISE_TEST_MEDIA_ROOT") or VAR_DIR / "test-media")
(VAR_DIR / "static").mkdir(parents=True, exist_ok=True)
# Throttle counters of one run must not meet another run's (ids restart with each test database);
# the web processes a test starts share the test run's prefix through CLIPWISE_TEST_CACHE_PREFIX.
CACHES["default"]["KEY_PREFIX"] = os.environ.get("CLIPWISE_TEST_CACHE_PREFIX") or f"clipwise-test-{os.getpid()}"  # noqa: F405
