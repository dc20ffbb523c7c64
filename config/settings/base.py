"""Settings shared by every environment, safe on their own: every value from the environment, no demo defaults."""

import os
from pathlib import Path

import dj_database_url
from django.core.exceptions import ImproperlyConfigured

BASE_DIR = Path(__file__).resolve().parent.parent.parent
VAR_DIR = Path(os.environ.get("CLIPWISE_VAR_DIR", BASE_DIR / "var"))


def env_bool(name: str, default: bool) -> bool:
    """Read a boolean from the environment ("1", "true", "yes", "on" are true)."""
    value = os.environ.get(name)
    if value is None:
        return default
    return value.strip().lower() in {"1", "true", "yes", "on"}


def env_int(name: str, default: int) -> int:
    """Read an integer from the environment, refusing a value that is not one."""
    value = os.environ.get(name, "").strip()
    if not value:
        return default
    try:
        return int(value)
    except ValueError:
        raise ImproperlyConfigured(f"{name} must be a whole number, not {value!r}.")


def env_list(name: str, default: list[str]) -> list[str]:
    """Read a comma-separated list from the environment (empty items dropped)."""
    value = os.environ.get(name)
    if value is None:
        return default
    return [item.strip() for item in value.split(",") if item.strip()]


def env_required(name: str, hint: str) -> str:
    """Read a value that has no safe default, refusing to start without it."""
    value = os.environ.get(name, "").strip()
    if not value:
        raise ImproperlyConfigured(f"{name} must be set: {hint}")
    return value


#: No built-in key: config.settings.production requires a strong one, dev and test set their own.
#: Left empty, Django refuses to sign anything ("The SECRET_KEY setting must not be empty").
SECRET_KEY = os.environ.get("SECRET_KEY", "")
DEBUG = env_bool("DEBUG", False)
ALLOWED_HOSTS = env_list("ALLOWED_HOSTS", [])

INSTALLED_APPS = [
    "django.contrib.admin",
    "django.contrib.auth",
    "django.contrib.contenttypes",
    "django.contrib.sessions",
    "django.contrib.messages",
    "django.contrib.staticfiles",
    "rest_framework",
    "drf_spectacular",
    "drf_spectacular_sidecar",
    "annotation",
    "qualification",
    "reward_models",
    "frontend",
]

MIDDLEWARE = [
    "django.middleware.security.SecurityMiddleware",
    "whitenoise.middleware.WhiteNoiseMiddleware",
    "django.contrib.sessions.middleware.SessionMiddleware",
    "django.middleware.common.CommonMiddleware",
    "django.middleware.csrf.CsrfViewMiddleware",
    "django.contrib.auth.middleware.AuthenticationMiddleware",
    "django.contrib.messages.middleware.MessageMiddleware",
    "django.middleware.clickjacking.XFrameOptionsMiddleware",
]

ROOT_URLCONF = "config.urls"
WSGI_APPLICATION = "config.wsgi.application"

TEMPLATES = [
    {
        "BACKEND": "django.template.backends.django.DjangoTemplates",
        "DIRS": [],
        "APP_DIRS": True,
        "OPTIONS": {
            "context_processors": [
                "django.template.context_processors.request",
                "django.contrib.auth.context_processors.auth",
                "django.contrib.messages.context_processors.messages",
            ],
        },
    },
]

DATABASE_URL = env_required(
    "DATABASE_URL",
    "it must point at PostgreSQL, for example postgres://clipwise:PASSWORD@127.0.0.1:5432/clipwise "
    "(the demo's settings, DJANGO_SETTINGS_MODULE=config.settings.dev, default to SQLite under var/).",
)
DATABASES = {"default": dj_database_url.parse(DATABASE_URL, conn_max_age=env_int("DB_CONN_MAX_AGE", 60))}
if DATABASES["default"]["ENGINE"].endswith("postgresql"):
    # Server-side binding lets psycopg prepare a statement after a few runs on a connection:
    # the lease and submit statements then skip PostgreSQL's planner (2-4 ms each) on the hot path.
    DATABASES["default"].setdefault("OPTIONS", {}).update(
        server_side_binding=env_bool("DB_SERVER_SIDE_BINDING", True),
        prepare_threshold=env_int("DB_PREPARE_THRESHOLD", 5) or None,
    )

DEFAULT_AUTO_FIELD = "django.db.models.BigAutoField"

AUTH_PASSWORD_VALIDATORS = [
    {"NAME": "django.contrib.auth.password_validation.MinimumLengthValidator", "OPTIONS": {"min_length": 8}},
    {"NAME": "django.contrib.auth.password_validation.CommonPasswordValidator"},
]

LANGUAGE_CODE = "en-us"
TIME_ZONE = "UTC"
USE_I18N = True
USE_TZ = True

STATIC_URL = "/static/"
STATIC_ROOT = Path(os.environ.get("STATIC_ROOT", VAR_DIR / "static"))
MEDIA_URL = "/media/"
MEDIA_ROOT = Path(os.environ.get("MEDIA_ROOT", VAR_DIR / "media"))

STORAGES = {
    "default": {"BACKEND": "django.core.files.storage.FileSystemStorage"},
    "staticfiles": {"BACKEND": "django.contrib.staticfiles.storage.StaticFilesStorage"},
}

#: ModelBackend with the user row cached between requests (annotation.access.auth_backends).
AUTHENTICATION_BACKENDS = ["annotation.access.auth_backends.CachedModelBackend"]
LOGIN_URL = "login"
LOGIN_REDIRECT_URL = "home"
LOGOUT_REDIRECT_URL = "login"

# --- Celery -----------------------------------------------------------------------
CELERY_BROKER_URL = env_required(
    "CELERY_BROKER_URL",
    "it must point at Redis, for example redis://:PASSWORD@127.0.0.1:6379/0 "
    "(the demo's settings, DJANGO_SETTINGS_MODULE=config.settings.dev, default to a file-system broker under var/).",
)
# Longer than the longest task (training's hard limit), so a late ack is safe.
CELERY_BROKER_TRANSPORT_OPTIONS = {"visibility_timeout": 4 * 3600}
CELERY_TASK_IGNORE_RESULT = True
#: Results are off by default (progress lives in the database); the tests read some back.
CELERY_RESULT_BACKEND = os.environ.get("CELERY_RESULT_BACKEND") or None
CELERY_TASK_ACKS_LATE = True
CELERY_TASK_REJECT_ON_WORKER_LOST = True
CELERY_WORKER_PREFETCH_MULTIPLIER = 1
CELERY_TASK_SERIALIZER = "json"
CELERY_ACCEPT_CONTENT = ["json"]
CELERY_WORKER_HIJACK_ROOT_LOGGER = False
CELERY_BROKER_CONNECTION_RETRY_ON_STARTUP = True

# --- Cache (API throttling) ----------------------------------------------------------
#: Redis wherever the broker is Redis (production, tests); local memory in the demo.
CLIPWISE_CACHE_URL = os.environ.get("CLIPWISE_CACHE_URL") or (
    CELERY_BROKER_URL if CELERY_BROKER_URL.startswith(("redis://", "rediss://")) else ""
)
if CLIPWISE_CACHE_URL:
    CACHES = {
        "default": {
            "BACKEND": "django.core.cache.backends.redis.RedisCache",
            "LOCATION": CLIPWISE_CACHE_URL,
            "KEY_PREFIX": os.environ.get("CLIPWISE_CACHE_PREFIX", "clipwise"),
        }
    }
else:
    CACHES = {"default": {"BACKEND": "django.core.cache.backends.locmem.LocMemCache", "LOCATION": "clipwise"}}

#: Sessions are read on every request: where there is Redis, from process memory for up to
#: 3 s (annotation.access.session_store), then from Redis, falling back to the database, where they
#: are also written; from the database in the demo.
SESSION_ENGINE = os.environ.get(
    "SESSION_ENGINE", "annotation.access.session_store" if CLIPWISE_CACHE_URL else "django.contrib.sessions.backends.db"
)

# --- REST framework ---------------------------------------------------------------
REST_FRAMEWORK = {
    "DEFAULT_SCHEMA_CLASS": "annotation.core.http.ClipwiseAutoSchema",
    "DEFAULT_AUTHENTICATION_CLASSES": ["rest_framework.authentication.SessionAuthentication"],
    "DEFAULT_PERMISSION_CLASSES": ["rest_framework.permissions.IsAuthenticated"],
    "DEFAULT_PAGINATION_CLASS": "rest_framework.pagination.LimitOffsetPagination",
    "PAGE_SIZE": 100,
    "EXCEPTION_HANDLER": "annotation.core.http.exception_handler",
}
SPECTACULAR_SETTINGS = {
    "TITLE": "Clipwise API",
    "DESCRIPTION": "Human preference collection for robot learning.",
    "VERSION": "0.1.0",
    "SWAGGER_UI_DIST": "SIDECAR",
    "SWAGGER_UI_FAVICON_HREF": "SIDECAR",
    "REDOC_DIST": "SIDECAR",
    "COMPONENT_SPLIT_REQUEST": True,
    "SERVE_INCLUDE_SCHEMA": False,
    "SERVE_PERMISSIONS": ["rest_framework.permissions.AllowAny"],
    "ENUM_NAME_OVERRIDES": {
        "ScreenChoiceEnum": "annotation.labeling.rules.SCREEN_CHOICES",
        "SegmentChoiceEnum": "annotation.models.Choice",
        "AgreementEnum": "annotation.datasets.filters.AGREEMENT_LEVELS",
    },
}
#: Requests per API token (or per session user on ML endpoints): "<n>/<second|minute|hour|day>".
CLIPWISE_API_TOKEN_RATE = os.environ.get("CLIPWISE_API_TOKEN_RATE", "600/minute")
#: Key of the per-project salted hash that stands for an annotator in the ML API and exports.
#: Dev and test settings recompute it after setting their own SECRET_KEY.
CLIPWISE_ANONYMISATION_KEY = os.environ.get("CLIPWISE_ANONYMISATION_KEY") or SECRET_KEY

# --- Clipwise ---------------------------------------------------------------------
#: Upload limits for trajectory .npz files.
CLIPWISE_UPLOAD_MAX_BYTES = env_int("CLIPWISE_UPLOAD_MAX_BYTES", 50 * 1024 * 1024)
CLIPWISE_UPLOAD_MAX_STEPS = env_int("CLIPWISE_UPLOAD_MAX_STEPS", 100000)
#: How often a failed render is retried before the clip stays failed.
CLIPWISE_RENDER_MAX_ATTEMPTS = env_int("CLIPWISE_RENDER_MAX_ATTEMPTS", 3)

LOGGING = {
    "version": 1,
    "disable_existing_loggers": False,
    "formatters": {"plain": {"format": "%(asctime)s %(levelname)s %(name)s: %(message)s"}},
    "handlers": {"console": {"class": "logging.StreamHandler", "formatter": "plain"}},
    "root": {"handlers": ["console"], "level": os.environ.get("LOG_LEVEL", "INFO")},
    "loggers": {"django.db.backends": {"level": "WARNING"}},
}
#: Nothing under MEDIA_ROOT is public: checked views (frontend.views.checked_media) send each file.
#: Empty: Django streams the file (demo, tests). A prefix such as "/_clipwise_media/": Django answers
#: with X-Accel-Redirect to that internal nginx location, which sends it (deploy/nginx/clipwise.conf).
CLIPWISE_MEDIA_ACCEL_PREFIX = os.environ.get("CLIPWISE_MEDIA_ACCEL_PREFIX", "")

# --- Security headers (safe everywhere; HTTPS-only settings are in production.py) -------
X_FRAME_OPTIONS = "DENY"
SECURE_CONTENT_TYPE_NOSNIFF = True
SECURE_REFERRER_POLICY = os.environ.get("SECURE_REFERRER_POLICY", "same-origin")
CSRF_TRUSTED_ORIGINS = env_list("CSRF_TRUSTED_ORIGINS", [])
