"""The compose stack keeps secrets in the env file, locks Redis, and puts nginx (TLS, HSTS) in front of web."""

import re

import pytest
import yaml
from config_helpers import ROOT, env_example

DEPLOY = ROOT / "deploy"
SECURITY_SNIPPET = "/etc/nginx/snippets/clipwise-security-headers.conf"


@pytest.fixture(scope="module")
def compose() -> dict:
    return yaml.safe_load((DEPLOY / "compose.yaml").read_text())


def _mounts(service: dict) -> dict[str, str]:
    """Container path -> host path of a service's bind mounts and volumes."""
    mounts = {}
    for entry in service.get("volumes", []):
        source, target = entry.split(":")[:2] if not entry.startswith("${") else entry.rsplit(":", 2)[:2]
        mounts[target] = source
    return mounts


def test_no_password_or_secret_is_written_in_the_compose_file(compose):
    text = (DEPLOY / "compose.yaml").read_text()
    assert not re.search(r"://[^/\s:@]*:[^@\s]+@", text), "a URL with a password in compose.yaml"
    for name, service in compose["services"].items():
        environment = service.get("environment") or {}
        keys = environment if isinstance(environment, dict) else [e.split("=")[0] for e in environment]
        assert not [k for k in keys if re.search("PASSWORD|SECRET|_URL", k)], name
    for name in ("db", "redis", "minio", "minio-bucket", "web", "render", "train", "default", "quality", "beat"):
        assert compose["services"][name]["env_file"] == "clipwise.env", name


def test_the_env_example_holds_the_passwords_compose_needs():
    example = env_example()
    assert example["DJANGO_SETTINGS_MODULE"] == "config.settings.production"
    assert example["SECRET_KEY"] == ""  # refused until the operator sets one
    assert example["POSTGRES_PASSWORD"] and example["POSTGRES_PASSWORD"] in example["DATABASE_URL"]
    assert example["REDIS_PASSWORD"] and f":{example['REDIS_PASSWORD']}@" in example["CELERY_BROKER_URL"]


def test_redis_requires_the_password_from_the_env_file_and_keeps_an_append_only_file(compose):
    redis = compose["services"]["redis"]
    command = " ".join(redis["command"])
    assert '--requirepass "$$REDIS_PASSWORD"' in command
    assert "${REDIS_PASSWORD:?" in command.replace("$$", "$")  # no password, no Redis
    assert "--appendonly yes" in command
    assert _mounts(redis)["/data"] == "redisdata"
    assert "redisdata" in compose["volumes"]


def test_nginx_proxies_to_the_web_service_which_is_not_published(compose):
    nginx = compose["services"]["nginx"]
    mounts = _mounts(nginx)
    upstream = (DEPLOY / mounts["/etc/nginx/conf.d/clipwise-upstream.conf"]).read_text()
    assert re.search(r"upstream clipwise_web \{ server web:8000;", upstream)
    assert "127.0.0.1" not in upstream
    site = (DEPLOY / mounts["/etc/nginx/conf.d/default.conf"]).read_text()
    assert "proxy_pass http://clipwise_web;" in site
    assert "upstream" not in re.sub(r"#.*", "", site)  # defined once, beside the site
    assert "ports" not in compose["services"]["web"]
    assert "--bind 0.0.0.0:8000" in compose["services"]["web"]["command"]
    assert set(nginx["ports"]) == {"80:80", "443:443", "8443:8443"}  # 8443: the object store for browsers


def test_certificates_are_mounted_read_only_where_nginx_reads_them(compose):
    nginx = compose["services"]["nginx"]
    entry = next(v for v in nginx["volumes"] if ":/etc/letsencrypt:" in v)
    assert entry.endswith(":ro")
    site = (DEPLOY / "nginx" / "clipwise.conf").read_text()
    for directive in ("ssl_certificate", "ssl_certificate_key"):
        path = re.search(rf"^\s*{directive}\s+(\S+);", site, re.M).group(1)
        assert path.startswith("/etc/letsencrypt/"), directive


def test_nginx_sends_hsts_and_security_headers_on_every_answer(compose):
    mounts = _mounts(compose["services"]["nginx"])
    snippet = (DEPLOY / mounts[SECURITY_SNIPPET]).read_text()
    hsts = re.search(
        r'add_header Strict-Transport-Security "max-age=(\d+); includeSubDomains; preload" always;', snippet
    )
    assert hsts and int(hsts.group(1)) >= 365 * 24 * 3600
    assert 'add_header X-Content-Type-Options "nosniff" always;' in snippet
    assert 'add_header X-Frame-Options "DENY" always;' in snippet
    assert 'add_header Referrer-Policy "same-origin" always;' in snippet

    site = re.sub(r"#.*", "", (DEPLOY / "nginx" / "clipwise.conf").read_text())
    tls_server = site[site.index("listen 443") :]
    assert f"include {SECURITY_SNIPPET};" in tls_server.split("location")[0]
    # nginx drops the server's add_header in a location that has its own: each such one includes them again.
    locations = re.findall(r"location [^{]+\{(.*?)\n?\s*\}\n", tls_server, re.S)
    assert len(locations) == 3  # static, the internal media location (X-Accel-Redirect), the app
    assert "location /media/" not in tls_server  # media are never public: Django checks who asks
    for block in locations:
        if "add_header" in block:
            assert f"include {SECURITY_SNIPPET};" in block


def test_the_real_env_file_is_kept_out_of_git_and_out_of_the_image():
    assert "clipwise.env" in (DEPLOY / ".gitignore").read_text().split()
    assert "deploy/clipwise.env" in (DEPLOY / "Dockerfile.dockerignore").read_text().split()
    assert "COPY . ." in (DEPLOY / "Dockerfile").read_text()  # so the ignore file above is what keeps it out


def test_the_roles_share_no_disk_only_the_object_store_whose_keys_are_in_the_env_file(compose):
    roles = ("web", "render", "train", "default", "quality", "beat")
    for name in roles:
        assert "media" not in _mounts(compose["services"][name]).values(), f"{name} mounts a shared media volume"
        assert "minio-bucket" in compose["services"][name]["depends_on"], name
    assert "media" not in compose["volumes"] and _mounts(compose["services"]["minio"])["/data"] == "miniodata"
    assert "ports" not in compose["services"]["minio"]  # browsers reach it through nginx (TLS), not directly
    example = env_example()
    assert example["AWS_STORAGE_BUCKET_NAME"] and example["AWS_S3_ENDPOINT_URL"] == "http://minio:9000"
    assert example["AWS_SECRET_ACCESS_KEY"] == example["MINIO_ROOT_PASSWORD"]
    assert example["AWS_ACCESS_KEY_ID"] == example["MINIO_ROOT_USER"]
    media = (DEPLOY / _mounts(compose["services"]["nginx"])["/etc/nginx/conf.d/clipwise-media.conf"]).read_text()
    assert "proxy_pass http://minio:9000;" in media and "listen 8443 ssl" in media
    for header in ("ETag", "Last-Modified", "x-amz-checksum-crc32"):  # they tell clips apart (issue 15)
        assert f"proxy_hide_header {header};" in media


@pytest.fixture(scope="module")
def k8s() -> dict[tuple[str, str], dict]:
    docs = [d for d in yaml.safe_load_all((DEPLOY / "k8s" / "clipwise.yaml").read_text()) if d]
    return {(d["kind"], d["metadata"]["name"]): d for d in docs}


def test_the_kubernetes_example_has_one_deployment_per_role_and_a_migration_job(k8s):
    from config.celery import ALL_QUEUES

    deployments = {name.removeprefix("clipwise-"): d for (kind, name), d in k8s.items() if kind == "Deployment"}
    assert set(deployments) == {"web", "render", "train", "default", "quality", "beat"}
    consumed = set()
    for role, deployment in deployments.items():
        spec = deployment["spec"]["template"]["spec"]
        (container,) = spec["containers"]
        assert container["envFrom"] == [{"secretRef": {"name": "clipwise-env"}}], role  # settings only from the Secret
        assert not [e for e in container.get("env", []) if re.search("PASSWORD|SECRET|_URL", e["name"])], role
        assert "volumes" not in spec and "volumeMounts" not in container, f"{role} mounts a disk"  # no shared disk
        assert deployment["spec"]["selector"]["matchLabels"] == deployment["spec"]["template"]["metadata"]["labels"]
        command = " ".join(container["command"])
        if "-Q" in container["command"]:
            consumed |= set(container["command"][container["command"].index("-Q") + 1].split(","))
            assert command.startswith("celery -A config worker"), role
    assert consumed == set(ALL_QUEUES)  # every queue has its workers
    beat = deployments["beat"]["spec"]
    assert beat["replicas"] == 1 and beat["strategy"] == {"type": "Recreate"}  # never two schedulers
    web = deployments["web"]["spec"]["template"]["spec"]["containers"][0]
    assert "gunicorn config.wsgi" in " ".join(web["command"]) and web["readinessProbe"]
    assert k8s[("Service", "clipwise-web")]["spec"]["selector"] == {"app": "clipwise", "role": "web"}
    job = k8s[("Job", "clipwise-migrate")]["spec"]["template"]["spec"]
    assert job["containers"][0]["command"] == ["python", "manage.py", "migrate", "--noinput"]
    assert job["restartPolicy"] == "OnFailure"
