"""Settings shared by every environment, safe on their own: every value from the environment, no demo defaults."""

import os
from datetime import timedelta
from pathlib import Path
from urllib.parse import urlsplit

import dj_database_url
from csp.constants import NONE, SELF, UNSAFE_INLINE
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


def env_float(name: str, default: float) -> float:
    """Read a non-negative number from the environment, refusing a value that is not one."""
    value = os.environ.get(name, "").strip()
    if not value:
        return default
    try:
        number = float(value)
    except ValueError:
        number = -1.0
    if not number >= 0:
        raise ImproperlyConfigured(f"{name} must be a number of seconds, 0 or more, not {value!r}.")
    return number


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


def media_origins(*, bucket: str, endpoint: str | None, region: str | None) -> list[str]:
    """The origins a browser is redirected to for media: the object store's, as CSP source expressions.

    Empty without a bucket (media come from this site). With an endpoint (MinIO, R2, moto): its
    origin, and the bucket's virtual host on it. Without one: the bucket's AWS S3 hosts.
    """
    if not bucket:
        return []
    if endpoint:
        url = urlsplit(endpoint)
        return [f"{url.scheme}://{url.netloc}", f"{url.scheme}://{bucket}.{url.netloc}"]
    hosts = [f"{bucket}.s3.amazonaws.com"] + ([f"{bucket}.s3.{region}.amazonaws.com"] if region else [])
    return [f"https://{h}" for h in hosts]


def s3_media_storages(environ) -> dict:
    """The STORAGES entries for media on an S3-compatible object store, read from environ; {} without a bucket.

    ``default``: django-storages' S3 backend on a private bucket (no object ACL, so the bucket's
    own private policy holds), unique names as on the file system, and presigned GET URLs valid
    CLIPWISE_MEDIA_URL_EXPIRY_S seconds. ``media_urls``, when browsers reach the store at another
    address (CLIPWISE_MEDIA_PUBLIC_ENDPOINT_URL): the same bucket, used only to sign URLs for it.
    """
    bucket = environ.get("AWS_STORAGE_BUCKET_NAME", "")
    if not bucket:
        return {}
    endpoint = environ.get("AWS_S3_ENDPOINT_URL") or None
    options = {
        "bucket_name": bucket,
        "endpoint_url": endpoint,
        # None: boto3's own chain (an instance or pod role) finds them.
        "access_key": environ.get("AWS_ACCESS_KEY_ID") or None,
        "secret_key": environ.get("AWS_SECRET_ACCESS_KEY") or None,
        "region_name": environ.get("AWS_S3_REGION_NAME") or None,
        "addressing_style": environ.get("AWS_S3_ADDRESSING_STYLE") or None,  # "path" for MinIO
        "signature_version": "s3v4",
        "default_acl": None,
        "querystring_auth": True,
        "querystring_expire": int(environ.get("CLIPWISE_MEDIA_URL_EXPIRY_S") or 120),
        "file_overwrite": False,
        "location": environ.get("AWS_LOCATION", ""),  # a prefix inside the bucket
    }
    entries = {"default": {"BACKEND": "storages.backends.s3.S3Storage", "OPTIONS": options}}
    public = environ.get("CLIPWISE_MEDIA_PUBLIC_ENDPOINT_URL") or endpoint
    if public != endpoint:
        entries["media_urls"] = {
            "BACKEND": "storages.backends.s3.S3Storage",
            "OPTIONS": {**options, "endpoint_url": public},
        }
    return entries


#: No built-in key: config.settings.production requires a strong one, dev and test set their own.
#: Left empty, Django refuses to sign anything ("The SECRET_KEY setting must not be empty").
SECRET_KEY = os.environ.get("SECRET_KEY", "")
#: Old keys still accepted for signatures (sessions, password resets) while a new SECRET_KEY rolls out
#: (docs/OPERATIONS.md, "Rotating secrets"); comma-separated.
SECRET_KEY_FALLBACKS = env_list("SECRET_KEY_FALLBACKS", [])
DEBUG = env_bool("DEBUG", False)
ALLOWED_HOSTS = env_list("ALLOWED_HOSTS", [])

INSTALLED_APPS = [
    "django.contrib.admin",
    "django.contrib.auth",
    "django.contrib.contenttypes",
    "django.contrib.sessions",
    "django.contrib.messages",
    "django.contrib.staticfiles",
    "axes",
    "csp",
    "rest_framework",
    "drf_spectacular",
    "drf_spectacular_sidecar",
    "auditlog",
    "annotation",
    "qualification",
    "reward_models",
    "frontend",
]

MIDDLEWARE = [
    # Outermost: runs a request's after_response calls (a honeypot answer's scoring) once its response is sent.
    "annotation.core.after_response.AfterResponseMiddleware",
    "django.middleware.security.SecurityMiddleware",
    "whitenoise.middleware.WhiteNoiseMiddleware",
    "django.contrib.sessions.middleware.SessionMiddleware",
    "django.middleware.common.CommonMiddleware",
    "django.middleware.csrf.CsrfViewMiddleware",
    "django.contrib.auth.middleware.AuthenticationMiddleware",
    # Who made each audited change (the signed-in user, or the API token's once DRF has authenticated it).
    "annotation.access.audit.AuditActorMiddleware",
    # Django's, with the message storage made on first use (annotation/core/middleware.py).
    "annotation.core.middleware.LazyMessageMiddleware",
    "django.middleware.clickjacking.XFrameOptionsMiddleware",
    # django-csp's, with the settings' policy built once a process (annotation/core/middleware.py).
    "annotation.core.middleware.ConstantPolicyCSPMiddleware",
    # Last, as django-axes asks: turns a locked-out sign-in into annotation.access.auth_backends.lockout_response.
    "axes.middleware.AxesMiddleware",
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
    {"NAME": "django.contrib.auth.password_validation.UserAttributeSimilarityValidator"},
    {"NAME": "django.contrib.auth.password_validation.MinimumLengthValidator", "OPTIONS": {"min_length": 12}},
    {"NAME": "django.contrib.auth.password_validation.CommonPasswordValidator"},
    {"NAME": "django.contrib.auth.password_validation.NumericPasswordValidator"},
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

# --- Media storage (docs/adr/0030-object-storage.md) ------------------------------------
#: Every file (clips, posters, frames, trajectories, MJCF models, exports, bundles) goes through
#: Django's storage API. Without a bucket: files under MEDIA_ROOT (the demo, one machine). With
#: AWS_STORAGE_BUCKET_NAME: django-storages' S3 backend (AWS S3, MinIO, R2, any S3-compatible
#: store), a private bucket that web and workers share instead of a disk. Credentials come from
#: AWS_ACCESS_KEY_ID / AWS_SECRET_ACCESS_KEY (or the host's role), read by boto3.
AWS_STORAGE_BUCKET_NAME = os.environ.get("AWS_STORAGE_BUCKET_NAME", "")
#: The store's API address as web and workers reach it (empty: AWS S3 itself).
AWS_S3_ENDPOINT_URL = os.environ.get("AWS_S3_ENDPOINT_URL", "") or None
#: The address browsers reach the store at, when it differs (compose: http://minio:9000 inside,
#: https://media.example.org outside): presigned URLs are signed for this host.
CLIPWISE_MEDIA_PUBLIC_ENDPOINT_URL = os.environ.get("CLIPWISE_MEDIA_PUBLIC_ENDPOINT_URL", "") or AWS_S3_ENDPOINT_URL
#: Seconds a presigned media URL stays valid. Django checks who asks on every request and then
#: redirects; the browser follows at once, so the URL need only outlive one clip's download.
CLIPWISE_MEDIA_URL_EXPIRY_S = env_int("CLIPWISE_MEDIA_URL_EXPIRY_S", 120)
STORAGES.update(s3_media_storages(os.environ))

#: django-axes first (it refuses a locked-out sign-in), then ModelBackend with the user row cached
#: between requests (annotation.access.auth_backends).
AUTHENTICATION_BACKENDS = [
    "axes.backends.AxesStandaloneBackend",
    "annotation.access.auth_backends.CachedModelBackend",
]
# --- Login throttling (django-axes) ------------------------------------------------
#: 10 failed sign-ins of one username from one address lock that pair out for 15 minutes;
#: a failure during the lockout starts the 15 minutes again, a success clears the count.
#: Attempts are kept in PostgreSQL (the database handler), so throttling needs no Redis.
# --- Audit log (django-auditlog; docs/adr/0028-audit-log.md) -----------------------------------------
# Every change of these rows through a model save or delete (the admin, the PM pages, the API,
# services that save()) is logged with its old and new values, the actor and the project.
AUDITLOG_INCLUDE_TRACKING_MODELS = (
    {"model": "annotation.project"},
    {"model": "annotation.membership"},
    {"model": "annotation.invitation", "mask_fields": ["token"]},
    {"model": "annotation.apitoken", "mask_fields": ["key_hash"], "exclude_fields": ["last_used_at"]},
    {"model": "annotation.pair", "include_fields": ["kind", "required_votes", "priority", "state"]},
    {"model": "annotation.judgementvoid"},
    {"model": "qualification.goldpair"},
    {"model": "qualification.goldpoolsettings"},
    {"model": "reward_models.syntheticannotator", "exclude_fields": ["labels_given", "labels_requested", "note"]},
    {
        "model": "reward_models.rewardmodelrun",
        "include_fields": [
            "status",
            "cancel_requested",
            "architecture",
            "encoder_mode",
            "ensemble_size",
            "hyperparameters",
            "label_filter",
            "voters",
            "base_run",
            "init_from",
            "created_by",
        ],
    },
    {
        "model": "auth.user",
        "mask_fields": ["password"],
        "exclude_fields": ["last_login"],
        "m2m_fields": ["groups", "user_permissions"],
    },
)
#: A masked value (a password hash, a token) shows only that it changed.
AUDITLOG_MASK_CALLABLE = "annotation.access.audit.mask"
#: Rows named by an entry are read through the base manager: Judgement.objects hides voided judgements,
#: and a void's entry must still name its judgement.
AUDITLOG_USE_BASE_MANAGER = True

AXES_FAILURE_LIMIT = env_int("AXES_FAILURE_LIMIT", 10)
AXES_COOLOFF_TIME = timedelta(minutes=env_int("AXES_COOLOFF_MINUTES", 15))
AXES_LOCKOUT_PARAMETERS = [["username", "ip_address"]]
AXES_RESET_ON_SUCCESS = True
AXES_LOCKOUT_CALLABLE = "annotation.access.auth_backends.lockout_response"
AXES_CLIENT_IP_CALLABLE = "annotation.access.auth_backends.client_ip"
AXES_HANDLER = "axes.handlers.database.AxesDatabaseHandler"
#: Only the last X-Forwarded-For hop (our nginx's) names the client; on in production.
CLIPWISE_BEHIND_PROXY = env_bool("CLIPWISE_BEHIND_PROXY", False)
LOGIN_URL = "login"
LOGIN_REDIRECT_URL = "home"
LOGOUT_REDIRECT_URL = "login"

# --- Celery -----------------------------------------------------------------------
CELERY_BROKER_URL = env_required(
    "CELERY_BROKER_URL",
    "it must point at Redis, for example redis://:PASSWORD@127.0.0.1:6379/0 "
    "(the demo's settings, DJANGO_SETTINGS_MODULE=config.settings.dev, default to a file-system broker under var/).",
)
# Redis redelivers a message not acked within the visibility timeout. Tasks ack late, so the
# timeout must be longer than the longest task (training's hard limit, 2 h 2 min) and than any
# countdown (at most 60 s): a shorter one would hand a live task's message to a second worker.
# Recovery from a killed worker does not wait for it: a claim whose heartbeat is older than its
# expiry (below) is taken over by the outbox sweep within minutes. Hence 2.5 h, not more.
#: A broker that keeps its connections open but does not answer (a hung Redis, a route that drops
#: packets) must not hold a request or a worker for good: a publish, connect or read waits at most
#: this long, then fails (a publish is logged and the outbox sweep sends it later: annotation.core.jobs).
#: Longer than the workers' BRPOP wait (kombu's brpop_timeout, 1 s), so an idle worker is never cut off.
CLIPWISE_BROKER_SOCKET_TIMEOUT_S = env_int("CLIPWISE_BROKER_SOCKET_TIMEOUT_S", 5)
CELERY_BROKER_TRANSPORT_OPTIONS = {
    "visibility_timeout": int(2.5 * 3600),
    "socket_timeout": CLIPWISE_BROKER_SOCKET_TIMEOUT_S,
    "socket_connect_timeout": CLIPWISE_BROKER_SOCKET_TIMEOUT_S,
}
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
            # A Redis that is down or unreachable must cost a request little: callers fail open
            # (annotation.access.fail_open), after at most this wait.
            "OPTIONS": {"socket_connect_timeout": 0.5, "socket_timeout": 0.5},
        }
    }
else:
    CACHES = {"default": {"BACKEND": "django.core.cache.backends.locmem.LocMemCache", "LOCATION": "clipwise"}}

#: Sessions are read on every request: from process memory for up to 3 s
#: (annotation.access.session_store), then from the database, where they are written. Not from
#: Redis: signed-in pages must keep working while Redis is down (see the module's docstring).
SESSION_ENGINE = os.environ.get("SESSION_ENGINE", "annotation.access.session_store")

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
    # Nothing from outside the site (tests/e2e/test_api_docs.py): system fonts instead of Redoc's Google Fonts
    # (config/api_urls.py serves a template without their links), and no badge from Swagger's online validator.
    "REDOC_UI_SETTINGS": {
        "theme": {
            "typography": {
                "fontFamily": "system-ui, -apple-system, 'Segoe UI', Roboto, 'DejaVu Sans', sans-serif",
                "headings": {"fontFamily": "system-ui, -apple-system, 'Segoe UI', Roboto, 'DejaVu Sans', sans-serif"},
                "code": {"fontFamily": "ui-monospace, 'DejaVu Sans Mono', monospace"},
            }
        }
    },
    "SWAGGER_UI_SETTINGS": {"deepLinking": True, "validatorUrl": None},
    "COMPONENT_SPLIT_REQUEST": True,
    "SERVE_INCLUDE_SCHEMA": False,
    # The schema and its two reference pages are for staff, PMs and ML engineers (session or token), not public.
    "SERVE_PERMISSIONS": ["annotation.access.drf.SchemaReader"],
    "SERVE_AUTHENTICATION": [
        "annotation.access.drf.TokenAuthentication",
        "rest_framework.authentication.SessionAuthentication",
    ],
    "ENUM_NAME_OVERRIDES": {
        "ScreenChoiceEnum": "annotation.labeling.rules.SCREEN_CHOICES",
        "SegmentChoiceEnum": "annotation.models.Choice",
        "AgreementEnum": "annotation.datasets.filters.AGREEMENT_LEVELS",
        "TrajectoryStatusEnum": ["rendering", "ready", "failed"],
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
#: A honeypot's answer is scored by a worker at a random moment within this many seconds after its
#: response (annotation.labeling.judging): neither the answer nor the annotator's next request
#: coincides with the scoring's work (ADR 0034). Pausing comes at most this much later.
CLIPWISE_HONEYPOT_SCORE_DELAY_S = env_float("CLIPWISE_HONEYPOT_SCORE_DELAY_S", 3.0)
#: The torch device of reward-model training in the train worker: "auto" (CUDA when the host has
#: it, else the CPU), "cpu", "cuda" or "cuda:N" (reward_models.services.execute.train_device).
CLIPWISE_TRAIN_DEVICE = os.environ.get("CLIPWISE_TRAIN_DEVICE", "auto")

# --- Claims and the outbox sweep (docs/OPERATIONS.md, "What each fault does and how it heals") ---
#: A worker claims a clip, an export or a run and refreshes its heartbeat_at while it works; a
#: claim whose heartbeat is older than its expiry belongs to a dead worker and is taken over.
#: Render: longer than the render task's hard limit (180 s), after which no render is alive.
CLIPWISE_RENDER_CLAIM_EXPIRY_S = env_int("CLIPWISE_RENDER_CLAIM_EXPIRY_S", 240)
#: Export: the build beats at least every CLIPWISE_HEARTBEAT_S while it writes rows.
CLIPWISE_EXPORT_CLAIM_EXPIRY_S = env_int("CLIPWISE_EXPORT_CLAIM_EXPIRY_S", 300)
#: Run: training beats between steps and every CLIPWISE_HEARTBEAT_S within an epoch.
CLIPWISE_RUN_CLAIM_EXPIRY_S = env_int("CLIPWISE_RUN_CLAIM_EXPIRY_S", 600)
#: How often a worker writes its heartbeat at most (seconds).
CLIPWISE_HEARTBEAT_S = env_int("CLIPWISE_HEARTBEAT_S", 30)
#: A row waiting (clip pending, export pending, run queued) longer than this, whose queue in the
#: broker is empty, lost its message: the sweep publishes it again.
CLIPWISE_OUTBOX_REPUBLISH_AFTER_S = env_int("CLIPWISE_OUTBOX_REPUBLISH_AFTER_S", 60)
#: How often beat runs the sweeps: the environment variable CLIPWISE_OUTBOX_SWEEP_S (60 s), read by
#: config/celery.py where the schedule is.
#: Most rows of one kind a sweep publishes at once.
CLIPWISE_OUTBOX_BATCH = env_int("CLIPWISE_OUTBOX_BATCH", 500)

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
#: Content-Security-Policy (django-csp) on every page, the admin's included: scripts, styles,
#: media and connections from this site only; no inline script, no plugin, no framing.
#: style-src-attr allows style="" attributes (progress bars' widths; they cannot run code), not
#: <style> elements. The API docs pages add 'unsafe-inline' styles for Swagger UI and Redoc
#: (config.api_urls). CSP_REPORT_ONLY=1 sends it as Content-Security-Policy-Report-Only.
#: Where checked media redirect browsers to (the object store's presigned URLs), if anywhere.
CLIPWISE_MEDIA_ORIGINS = media_origins(
    bucket=AWS_STORAGE_BUCKET_NAME,
    endpoint=CLIPWISE_MEDIA_PUBLIC_ENDPOINT_URL,
    region=os.environ.get("AWS_S3_REGION_NAME"),
)
CONTENT_SECURITY_POLICY = {
    "DIRECTIVES": {
        "default-src": [SELF],
        "script-src": [SELF],
        "style-src": [SELF],
        "style-src-attr": [UNSAFE_INLINE],
        "img-src": [SELF, "data:", *CLIPWISE_MEDIA_ORIGINS],
        "media-src": [SELF, *CLIPWISE_MEDIA_ORIGINS],
        "font-src": [SELF],
        "connect-src": [SELF],
        "object-src": [NONE],
        "base-uri": [SELF],
        "form-action": [SELF],
        "frame-ancestors": [NONE],
    }
}
if env_bool("CSP_REPORT_ONLY", False):
    CONTENT_SECURITY_POLICY_REPORT_ONLY, CONTENT_SECURITY_POLICY = CONTENT_SECURITY_POLICY, None
X_FRAME_OPTIONS = "DENY"
SECURE_CONTENT_TYPE_NOSNIFF = True
SECURE_REFERRER_POLICY = os.environ.get("SECURE_REFERRER_POLICY", "same-origin")
CSRF_TRUSTED_ORIGINS = env_list("CSRF_TRUSTED_ORIGINS", [])

# --- Mail (invitations) -----------------------------------------------------------------
DEFAULT_FROM_EMAIL = os.environ.get("DEFAULT_FROM_EMAIL", "Clipwise <clipwise@localhost>")
