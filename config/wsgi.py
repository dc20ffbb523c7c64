"""WSGI entry point (gunicorn config.wsgi); production settings unless DJANGO_SETTINGS_MODULE says otherwise."""

import os

from django.core.wsgi import get_wsgi_application

# Production by default, not dev: a server started without the variable then either runs the
# real settings or refuses, naming the missing value (SECRET_KEY, DATABASE_URL, ...). It never
# serves DEBUG pages. The demo and the tests name their settings explicitly.
os.environ.setdefault("DJANGO_SETTINGS_MODULE", "config.settings.production")
application = get_wsgi_application()
