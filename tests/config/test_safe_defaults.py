"""Settings fail closed: base is safe alone, and entry points started without settings never serve DEBUG pages."""

from config_helpers import GOOD, run, run_python

SERVICES = {"DATABASE_URL": GOOD["DATABASE_URL"], "CELERY_BROKER_URL": GOOD["CELERY_BROKER_URL"]}
#: One request through the WSGI application, as gunicorn would make it behind nginx.
WSGI_REQUEST = """
import io, os, sys
from wsgiref.util import setup_testing_defaults
import config.wsgi
environ = {"PATH_INFO": "/no-such-page/", "HTTP_HOST": "clipwise.example.org",
           "HTTP_X_FORWARDED_PROTO": "https", "wsgi.errors": io.StringIO()}
setup_testing_defaults(environ)
statuses = []
body = b"".join(config.wsgi.application(environ, lambda status, headers: statuses.append((status, dict(headers)))))
status, headers = statuses[0]
print(os.environ["DJANGO_SETTINGS_MODULE"])
print(status)
print(headers.get("Strict-Transport-Security"))
print("Traceback" in body.decode() or "URLconf" in body.decode())
"""


def test_base_settings_alone_have_debug_off_and_no_usable_secret_key():
    code = (
        "import django; django.setup(); from django.conf import settings; print(settings.DEBUG, settings.ALLOWED_HOSTS)\n"
        "try:\n    settings.SECRET_KEY\nexcept Exception as exc:\n    print(type(exc).__name__, exc)"
    )
    result = run_python(code, {"DJANGO_SETTINGS_MODULE": "config.settings.base", **SERVICES})
    assert result.returncode == 0, result.stderr[-2000:]
    lines = result.stdout.splitlines()
    assert lines[0] == "False []"
    assert lines[1] == "ImproperlyConfigured The SECRET_KEY setting must not be empty."


def test_base_settings_have_no_sqlite_or_file_system_broker_to_fall_back_on():
    for missing in ("DATABASE_URL", "CELERY_BROKER_URL"):
        env = {"DJANGO_SETTINGS_MODULE": "config.settings.base", **SERVICES}
        del env[missing]
        result = run_python("import django; django.setup()", env)
        assert result.returncode != 0
        assert f"{missing} must be set" in result.stderr


def test_wsgi_started_without_settings_module_refuses_for_a_missing_secret_key():
    env = {k: v for k, v in GOOD.items() if k not in {"DJANGO_SETTINGS_MODULE", "SECRET_KEY"}}
    result = run_python("import config.wsgi", env)
    assert result.returncode != 0
    assert "SECRET_KEY must be set to a random value of at least 50 characters in production" in result.stderr


def test_wsgi_started_without_settings_module_serves_production_pages(tmp_path):
    env = {k: v for k, v in GOOD.items() if k != "DJANGO_SETTINGS_MODULE"}
    result = run_python(WSGI_REQUEST, {**env, "STATIC_ROOT": str(tmp_path)})
    assert result.returncode == 0, result.stderr[-3000:]
    module, status, hsts, debug_page = result.stdout.splitlines()
    assert module == "config.settings.production"
    assert status.startswith("404")
    assert hsts == "max-age=31536000; includeSubDomains; preload"
    assert debug_page == "False"


def test_celery_worker_started_without_settings_module_uses_production_and_refuses_unsafe_settings():
    env = {k: v for k, v in GOOD.items() if k != "DJANGO_SETTINGS_MODULE"}
    started = run(["-m", "celery", "-A", "config", "report"], env)
    assert started.returncode == 0, started.stderr[-2000:]
    assert "\nDEBUG: False\n" in started.stdout

    refused = run(["-m", "celery", "-A", "config", "worker", "-Q", "default", "-c", "1"], {**env, "DEBUG": "1"})
    assert refused.returncode != 0
    assert "DEBUG must be off in production: set DEBUG=0" in refused.stderr


def test_manage_py_migrate_without_settings_module_refuses_instead_of_using_the_demo_database(tmp_path):
    result = run_python("", {"CLIPWISE_VAR_DIR": str(tmp_path)}, "migrate")
    assert result.returncode != 0
    assert "DATABASE_URL must be set" in result.stderr
    assert "DJANGO_SETTINGS_MODULE=config.settings.dev" in result.stderr
    assert not (tmp_path / "clipwise.sqlite3").exists()


def test_manage_py_shell_without_settings_module_uses_the_demo_settings(tmp_path):
    code = "from django.conf import settings as s; print(s.SETTINGS_MODULE, s.DEBUG, s.DATABASES['default']['ENGINE'])"
    result = run_python("", {"CLIPWISE_VAR_DIR": str(tmp_path)}, "shell", "-c", code)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.split()[-3:] == ["config.settings.dev", "True", "django.db.backends.sqlite3"]
