"""Production settings: HTTPS-only cookies and headers, and a refusal to start on any unsafe value."""

import os

from django.core.exceptions import ImproperlyConfigured

from config.settings.base import *  # noqa: F403
from config.settings.base import (
    ALLOWED_HOSTS,
    CELERY_BROKER_URL,
    DATABASES,
    DEBUG,
    SECRET_KEY,
    env_bool,
    env_int,
)

_SEE = "Set it in the environment (deploy/clipwise.env.example lists every value)."

if DEBUG:
    raise ImproperlyConfigured(f"DEBUG must be off in production: set DEBUG=0. {_SEE}")
# The same bar as `manage.py check --deploy` (security.W009): 50 characters, 5 different ones.
if len(SECRET_KEY) < 50 or len(set(SECRET_KEY)) < 5 or SECRET_KEY.startswith(("clipwise-insecure", "django-insecure")):
    raise ImproperlyConfigured(
        "SECRET_KEY must be set to a random value of at least 50 characters in production, "
        f'for example: python -c "import secrets; print(secrets.token_urlsafe(50))". {_SEE}'
    )
if not ALLOWED_HOSTS:
    raise ImproperlyConfigured(
        f"ALLOWED_HOSTS must list the site's host names, for example clipwise.example.org. {_SEE}"
    )
if not DATABASES["default"]["ENGINE"].endswith("postgresql"):
    raise ImproperlyConfigured(f"DATABASE_URL must point at PostgreSQL in production (postgres://...). {_SEE}")
if not CELERY_BROKER_URL.startswith(("redis://", "rediss://")):
    raise ImproperlyConfigured(f"CELERY_BROKER_URL must point at Redis in production (redis://...). {_SEE}")

# --- HTTPS: nginx terminates TLS and says so in X-Forwarded-Proto (deploy/nginx/clipwise.conf) ---
SECURE_PROXY_SSL_HEADER = ("HTTP_X_FORWARDED_PROTO", "https")
#: Redirect plain HTTP to HTTPS here too (nginx already does for port 80).
SECURE_SSL_REDIRECT = env_bool("SECURE_SSL_REDIRECT", True)
#: Browsers remember to use HTTPS only for this long. Start lower (3600) while trying TLS out;
#: preload lists require a year, subdomains included.
SECURE_HSTS_SECONDS = env_int("SECURE_HSTS_SECONDS", 365 * 24 * 3600)
SECURE_HSTS_INCLUDE_SUBDOMAINS = env_bool("SECURE_HSTS_INCLUDE_SUBDOMAINS", True)
SECURE_HSTS_PRELOAD = env_bool("SECURE_HSTS_PRELOAD", True)
SESSION_COOKIE_SECURE = True
CSRF_COOKIE_SECURE = True

#: Media: the S3 backend when AWS_STORAGE_BUCKET_NAME is set (config.settings.base), else MEDIA_ROOT.
STORAGES = {**STORAGES, "staticfiles": {"BACKEND": "whitenoise.storage.CompressedManifestStaticFilesStorage"}}  # noqa: F405
#: gunicorn sits behind nginx: login throttling reads the client from nginx's X-Forwarded-For hop.
CLIPWISE_BEHIND_PROXY = env_bool("CLIPWISE_BEHIND_PROXY", True)
#: nginx sends checked media from its internal location (deploy/nginx/clipwise.conf).
CLIPWISE_MEDIA_ACCEL_PREFIX = os.environ.get("CLIPWISE_MEDIA_ACCEL_PREFIX", "/_clipwise_media/")
