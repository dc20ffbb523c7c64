"""Demo and development settings (`make demo`): SQLite, a file-system Celery broker, local media, DEBUG on."""

import os
from pathlib import Path

# The demo needs no services: its database and broker live under var/ unless the environment
# names others (the benchmarks point DATABASE_URL at PostgreSQL and the broker at Redis).
_var_dir = Path(os.environ.get("CLIPWISE_VAR_DIR", Path(__file__).resolve().parents[2] / "var"))
os.environ.setdefault("DATABASE_URL", f"sqlite:///{_var_dir / 'clipwise.sqlite3'}")
os.environ.setdefault("CELERY_BROKER_URL", "filesystem://")

from config.settings.base import *  # noqa: E402,F403
from config.settings.base import CELERY_BROKER_URL, DATABASES, VAR_DIR, env_bool, env_list  # noqa: E402

DEBUG = env_bool("DEBUG", True)
#: A key for the demo only: config.settings.production refuses it.
SECRET_KEY = os.environ.get("SECRET_KEY") or "clipwise-insecure-dev-key-never-use-in-production"
CLIPWISE_ANONYMISATION_KEY = os.environ.get("CLIPWISE_ANONYMISATION_KEY") or SECRET_KEY
ALLOWED_HOSTS = env_list("ALLOWED_HOSTS", ["127.0.0.1", "localhost"])

# No persistent connections under the development server: it runs each request in a new thread and
# never closes that thread's connection, so with base's CONN_MAX_AGE of 60 every request left an idle
# PostgreSQL connection open until garbage collection (bench/closed_loop.py's two loops filled
# max_connections in 45 minutes). Django's docs say as much; gunicorn's sync workers keep theirs.
DATABASES["default"]["CONN_MAX_AGE"] = 0

if DATABASES["default"]["ENGINE"].endswith("sqlite3"):
    # The demo runs a worker and the synthetic annotators beside the web process's threads:
    # - WAL (set on each new connection, below): readers never wait for the writer, nor it for them;
    # - transactions start IMMEDIATE: a transaction takes the write lock when it begins, so two
    #   never both read and then fail to upgrade ("database is locked" without waiting);
    # - a 30 s busy timeout: a writer waits (SQLite retries) for the one before it instead of failing.
    DATABASES["default"].setdefault("OPTIONS", {}).update(timeout=30, transaction_mode="IMMEDIATE")

    from django.db.backends.signals import connection_created

    def _sqlite_pragmas(sender, connection, **kwargs) -> None:
        """WAL, a busy timeout and NORMAL sync (safe under WAL) on every new SQLite connection."""
        if connection.vendor != "sqlite":
            return
        with connection.cursor() as cursor:
            cursor.execute("PRAGMA journal_mode=WAL")
            cursor.execute("PRAGMA busy_timeout=30000")
            cursor.execute("PRAGMA synchronous=NORMAL")

    connection_created.connect(_sqlite_pragmas, dispatch_uid="clipwise-sqlite-wal")

if CELERY_BROKER_URL.startswith("filesystem"):
    _broker_dir = VAR_DIR / "broker"
    CELERY_BROKER_TRANSPORT_OPTIONS = {
        "data_folder_in": str(_broker_dir),
        "data_folder_out": str(_broker_dir),
        "control_folder": str(_broker_dir / "control"),
        "store_processed": False,
    }

VAR_DIR.mkdir(parents=True, exist_ok=True)
(VAR_DIR / "broker").mkdir(parents=True, exist_ok=True)
(VAR_DIR / "static").mkdir(parents=True, exist_ok=True)

# Invitation emails are printed by the web process instead of sent (the demo contacts nothing outside).
EMAIL_BACKEND = os.environ.get("EMAIL_BACKEND", "django.core.mail.backends.console.EmailBackend")
