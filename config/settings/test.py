"""Test settings: PostgreSQL and Redis from the environment, defaulting to 127.0.0.1."""

import os

os.environ.setdefault("DATABASE_URL", "postgres://postgres@127.0.0.1:5432/clipwise")
os.environ.setdefault("CELERY_BROKER_URL", "redis://127.0.0.1:6379/15")
os.environ.setdefault("CELERY_RESULT_BACKEND", os.environ["CELERY_BROKER_URL"])

from config.settings.base import *  # noqa: E402,F403
from config.settings.base import VAR_DIR  # noqa: E402

PASSWORD_HASHERS = ["django.contrib.auth.hashers.MD5PasswordHasher"]
MEDIA_ROOT = VAR_DIR / "test-media"
(VAR_DIR / "static").mkdir(parents=True, exist_ok=True)
# Throttle counters of one run must not meet another run's (ids restart with each test database).
CACHES["default"]["KEY_PREFIX"] = f"clipwise-test-{os.getpid()}"  # noqa: F405
