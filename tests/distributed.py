"""The worker and browser tests once more, as the parts run when they are spread over hosts (`make test-distributed`).

    .venv/bin/python tests/distributed.py [pytest arguments]

- Media on an S3-compatible object store (moto's standalone server, started here, one private
  bucket), not on a disk: every file goes through Django's storage API.
- RabbitMQ as the broker (a virtual host of its own on 127.0.0.1:5672), Redis only as the cache
  and the result store.
- The suite's Celery worker and the test process (which is the web tier: Django's test client and
  the live server the browser tests drive) each on its own empty MEDIA_ROOT. Afterwards both must
  still be empty: nothing relied on a disk that another process could see.

tests/storage/ (its own hosts, S3 and RabbitMQ already) and tests/faults/ (they stop brokers and
kill workers of their own) are left to the main run. PostgreSQL, Redis and RabbitMQ must be up
(.ci/run starts them).
"""

import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))

from own_services import MotoS3, OwnRabbitVhost  # noqa: E402


def files_under(path: Path) -> list[str]:
    return sorted(str(p.relative_to(path)) for p in path.rglob("*") if p.is_file())


def main() -> int:
    s3, rabbit = MotoS3(), OwnRabbitVhost()
    s3.start()
    rabbit.start()
    redis = os.environ.get("CLIPWISE_DISTRIBUTED_REDIS", "redis://127.0.0.1:6379/13")
    with tempfile.TemporaryDirectory(prefix="clipwise-distributed-") as tmp:
        web_media, worker_media = Path(tmp, "web-media"), Path(tmp, "worker-media")
        web_media.mkdir()
        worker_media.mkdir()
        env = {
            **os.environ,
            **s3.env,
            "DJANGO_SETTINGS_MODULE": "config.settings.test",
            "CELERY_BROKER_URL": rabbit.url,
            "CELERY_RESULT_BACKEND": redis,
            "CLIPWISE_CACHE_URL": redis,
            "CLIPWISE_TEST_MEDIA_ROOT": str(web_media),
            "CLIPWISE_TEST_WORKER_MEDIA_ROOT": str(worker_media),
        }
        args = ["-m", "worker or browser", "--ignore", "tests/storage", "--ignore", "tests/faults", *sys.argv[1:]]
        print(f"media on {s3.endpoint}/{s3.BUCKET}, broker {rabbit.url}, results and cache on {redis}", flush=True)
        try:
            code = subprocess.run([sys.executable, "-m", "pytest", *args], cwd=ROOT, env=env).returncode
        finally:
            objects = len(s3.keys())
            s3.stop()
            rabbit.stop()
        left = {role: files_under(path) for role, path in (("web", web_media), ("worker", worker_media))}
        print(f"{objects} objects in the bucket; files on the web's disk: {len(left['web'])}, "
              f"on the worker's: {len(left['worker'])}")  # fmt: skip
        for role, names in left.items():
            if names:
                print(f"FAILED: the {role} process wrote to its MEDIA_ROOT: {names[:10]}")
                code = code or 1
    return code


if __name__ == "__main__":
    sys.exit(main())
