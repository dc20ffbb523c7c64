"""Production settings refuse to start unsafely, say what to set, and pass `check --deploy`."""

import json
import subprocess

import pytest
from config_helpers import GOOD, env_example, run_python


def _debug(env: dict[str, str]) -> subprocess.CompletedProcess:
    return run_python("import django; django.setup(); from django.conf import settings; print(settings.DEBUG)", env)


def test_production_starts_with_real_settings():
    result = _debug(GOOD)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.strip() == "False"


@pytest.mark.parametrize(
    "change, message",
    [
        ({"DEBUG": "1"}, "DEBUG must be off in production"),
        ({"SECRET_KEY": ""}, "SECRET_KEY must be set"),
        ({"SECRET_KEY": "short"}, "SECRET_KEY must be set"),
        ({"SECRET_KEY": "clipwise-insecure-dev-key-never-use-in-production-" + "x" * 10}, "SECRET_KEY must be set"),
        ({"ALLOWED_HOSTS": ""}, "ALLOWED_HOSTS must list the site's host names"),
        ({"DATABASE_URL": ""}, "DATABASE_URL must be set"),
        ({"DATABASE_URL": "sqlite:////tmp/clipwise.sqlite3"}, "DATABASE_URL must point at PostgreSQL"),
        ({"CELERY_BROKER_URL": ""}, "CELERY_BROKER_URL must be set"),
        ({"CELERY_BROKER_URL": "filesystem://"}, "CELERY_BROKER_URL must point at Redis"),
    ],
    ids=["debug on", "no secret", "weak secret", "dev secret", "no hosts", "no database", "sqlite", "no broker",
         "file-system broker"],
)  # fmt: skip
def test_production_refuses_unsafe_settings(change, message):
    env = {k: v for k, v in {**GOOD, **change}.items() if v != ""}
    result = _debug(env)
    assert result.returncode != 0
    assert message in result.stderr


def test_production_passes_check_deploy_with_the_env_example_and_a_real_key():
    env = {**env_example(), "SECRET_KEY": GOOD["SECRET_KEY"]}
    result = run_python("", env, "check", "--deploy", "--fail-level", "WARNING")
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-3000:]
    assert "System check identified no issues" in result.stdout


def test_the_env_example_is_refused_until_a_secret_key_is_set():
    result = run_python("", env_example(), "check", "--deploy")
    assert result.returncode != 0
    assert "SECRET_KEY must be set to a random value of at least 50 characters" in result.stderr


def test_check_deploy_catches_an_operator_turning_https_redirect_off():
    result = run_python("", {**GOOD, "SECURE_SSL_REDIRECT": "0"}, "check", "--deploy", "--fail-level", "WARNING")
    assert result.returncode != 0
    assert "security.W008" in result.stderr + result.stdout


def test_production_sends_hsts_secure_cookies_and_security_headers():
    code = (
        "import django; django.setup(); from django.conf import settings as s; "
        "print(s.SECURE_HSTS_SECONDS, s.SECURE_HSTS_INCLUDE_SUBDOMAINS, s.SECURE_HSTS_PRELOAD, s.SECURE_SSL_REDIRECT, "
        "s.SESSION_COOKIE_SECURE, s.CSRF_COOKIE_SECURE, s.SECURE_CONTENT_TYPE_NOSNIFF, s.SECURE_REFERRER_POLICY, "
        "s.X_FRAME_OPTIONS, s.CSRF_TRUSTED_ORIGINS, s.SECURE_PROXY_SSL_HEADER)"
    )
    result = run_python(code, GOOD)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.split(" ", 10)[:10] == [
        "31536000", "True", "True", "True", "True", "True", "True", "same-origin", "DENY",
        "['https://clipwise.example.org']",
    ]  # fmt: skip
    assert "HTTP_X_FORWARDED_PROTO" in result.stdout


def test_hsts_options_come_from_the_environment():
    env = {**GOOD, "SECURE_HSTS_SECONDS": "3600", "SECURE_HSTS_INCLUDE_SUBDOMAINS": "0", "SECURE_HSTS_PRELOAD": "0"}
    code = (
        "import django; django.setup(); from django.conf import settings as s; "
        "print(s.SECURE_HSTS_SECONDS, s.SECURE_HSTS_INCLUDE_SUBDOMAINS, s.SECURE_HSTS_PRELOAD)"
    )
    result = run_python(code, env)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.split() == ["3600", "False", "False"]


def test_with_the_env_example_media_live_in_the_private_bucket_and_urls_are_signed_for_the_browsers_host():
    code = """
import django; django.setup()
import json
from django.conf import settings
from django.core.files.storage import default_storage, storages
from annotation.media.storage import storage_presigned_url, storage_presigns
csp = settings.CONTENT_SECURITY_POLICY["DIRECTIVES"]
print(json.dumps({
    "backend": type(storages["default"]).__name__,
    "presigns": storage_presigns(),
    "url": storage_presigned_url("clips/ab/x/clip.mp4", content_type="video/mp4"),
    "media_src": csp["media-src"], "img_src": csp["img-src"], "default_acl": default_storage.default_acl,
}))
"""
    env = {**env_example(), "SECRET_KEY": GOOD["SECRET_KEY"]}
    result = run_python(code, env)  # signing needs no request: nothing listens on minio:9000 here
    assert result.returncode == 0, result.stderr[-3000:]
    got = json.loads(result.stdout.strip().splitlines()[-1])
    assert got["backend"] == "S3Storage" and got["presigns"] and got["default_acl"] is None
    assert got["url"].startswith("https://clipwise.example.org:8443/clipwise-media/clips/ab/x/clip.mp4?")
    assert "X-Amz-Expires=120" in got["url"] and "response-content-type=video%2Fmp4" in got["url"]
    assert (
        "https://clipwise.example.org:8443" in got["media_src"]
        and "https://clipwise.example.org:8443" in got["img_src"]
    )


def test_without_a_bucket_production_keeps_media_on_the_file_system_and_the_csp_on_this_site():
    code = (
        "import django; django.setup(); from django.conf import settings; "
        "print(settings.STORAGES['default']['BACKEND'], settings.CONTENT_SECURITY_POLICY['DIRECTIVES']['media-src'])"
    )
    result = run_python(code, GOOD)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.strip().endswith("django.core.files.storage.FileSystemStorage [\"'self'\"]")
