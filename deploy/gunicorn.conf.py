"""gunicorn configuration for the Clipwise web process (sync workers, as measured best on 2 cores)."""

import multiprocessing
import os

bind = os.environ.get("GUNICORN_BIND", "127.0.0.1:8000")
# About 1.5 sync workers per core: more changed nothing on the 2-core box, gthread doubled tail latency.
workers = int(os.environ.get("GUNICORN_WORKERS", max(2, int(multiprocessing.cpu_count() * 1.5))))
worker_class = "sync"
timeout = 60
graceful_timeout = 30
keepalive = 5
# Recycle a worker after this many requests (a guard against slow leaks, not a known one).
# At 5,000 a worker under annotation load restarted about once a minute, and the requests that
# met its re-import and cold connection set the p99 (178 vs 81 ms in bench/annotate_load.py).
max_requests = int(os.environ.get("GUNICORN_MAX_REQUESTS", "100000"))
max_requests_jitter = max_requests // 10
accesslog = "-"
errorlog = "-"
forwarded_allow_ips = os.environ.get("FORWARDED_ALLOW_IPS", "127.0.0.1")
