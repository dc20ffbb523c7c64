"""`make demo`'s main job on embedded defaults: SQLite, the file-system broker, a real worker."""

import contextlib
import json
import os
import sqlite3
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from frontend.demo import DEMO_ROLLOUTS

ROOT = Path(__file__).resolve().parent.parent

pytestmark = pytest.mark.slow


def _demo_env(var_dir: Path) -> dict[str, str]:
    env = {
        k: v for k, v in os.environ.items() if k not in {"DATABASE_URL", "CELERY_BROKER_URL", "CELERY_RESULT_BACKEND"}
    }
    env.update(DJANGO_SETTINGS_MODULE="config.settings.dev", CLIPWISE_VAR_DIR=str(var_dir), MUJOCO_GL="egl")
    return env


def _demo(env: dict, *, timeout: int) -> subprocess.CompletedProcess:
    """`manage.py demo --no-serve` as `make demo` runs it, output captured."""
    cmd = [sys.executable, "manage.py", "demo", "--no-serve"]
    return subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)


def test_demo_builds_renders_and_serves_on_embedded_defaults(tmp_path):
    env = _demo_env(tmp_path)
    first = _demo(env, timeout=900)
    assert first.returncode == 0, first.stdout[-3000:] + first.stderr[-3000:]
    db = sqlite3.connect(tmp_path / "clipwise.sqlite3")
    ready = db.execute("SELECT count(*) FROM annotation_clip WHERE status = 'ready'").fetchone()[0]
    assert ready >= 40
    pools = dict(db.execute("SELECT use, count(*) FROM qualification_goldpair GROUP BY use").fetchall())
    assert pools["qualification"] >= 40 and pools["honeypot"] >= 10
    clip_uses = db.execute(
        "SELECT max(n) FROM (SELECT s, count(*) AS n FROM (SELECT p.segment_a_id AS s FROM annotation_pair p "
        "JOIN qualification_goldpair g ON g.pair_id = p.id UNION ALL SELECT p.segment_b_id FROM annotation_pair p "
        "JOIN qualification_goldpair g ON g.pair_id = p.id) GROUP BY s)"
    ).fetchone()[0]
    assert clip_uses == 1  # every gold clip in one gold pair only
    assert (
        db.execute("SELECT count(*) FROM annotation_pair WHERE kind IN ('production', 'overlap')").fetchone()[0] >= 100
    )
    video = db.execute("SELECT video FROM annotation_clip WHERE status = 'ready' LIMIT 1").fetchone()[0]
    assert (tmp_path / "media" / video).stat().st_size > 5_000
    creds = json.loads((tmp_path / "demo-credentials.json").read_text())
    assert creds["username"] == "pm" and len(creds["password"]) >= 8
    pm_roles = db.execute(
        "SELECT m.role FROM annotation_membership m JOIN auth_user u ON u.id = m.user_id WHERE u.username = 'pm'"
    ).fetchall()
    assert pm_roles == [("pm",)]  # the demo PM runs the demo project (projects are tenants: ADR 0031)

    again = _demo(env, timeout=300)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "Reusing project" in again.stdout and "rolled out" not in again.stdout
    assert db.execute("SELECT count(*) FROM annotation_trajectory").fetchone()[0] == len(DEMO_ROLLOUTS)

    # The dev server serves the login page, and nothing under /media/: clips go through checked URLs
    # (tests/integrity/test_media_access.py; byte ranges in tests/annotation/rendering).
    server = subprocess.Popen(
        [sys.executable, "manage.py", "runserver", "127.0.0.1:8799", "--noreload"], cwd=ROOT, env=env,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        for _ in range(100):
            try:
                page = urllib.request.urlopen("http://127.0.0.1:8799/accounts/login/", timeout=2).read().decode()
                break
            except OSError:
                time.sleep(0.2)
        assert "Log in" in page
        req = urllib.request.Request(f"http://127.0.0.1:8799/media/{video}", headers={"Range": "bytes=0-99"})
        with pytest.raises(urllib.error.HTTPError) as refused:
            urllib.request.urlopen(req, timeout=5)
        assert refused.value.code == 404
    finally:
        server.terminate()
        server.wait(timeout=10)


def test_the_demo_database_takes_several_annotators_labeling_at_once(tmp_path):
    env = {**_demo_env(tmp_path), "PYTHONPATH": str(ROOT)}
    script = ROOT / "tests" / "demo_helpers" / "sqlite_labeling_load.py"
    run = subprocess.run(
        [sys.executable, str(script), "6", "8"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600
    )
    assert run.returncode == 0, run.stderr[-3000:]
    result = json.loads(run.stdout.strip().splitlines()[-1])
    assert result["journal_mode"] == "wal"
    assert result["errors"] == [], result["errors"][:5]
    assert result["votes"] == 6 * 8


def test_sigterm_stops_the_demo_and_its_worker_together(tmp_path):
    env = _demo_env(tmp_path)
    demo = subprocess.Popen(
        [sys.executable, "manage.py", "demo", "--no-build", "--port", "8797", "--concurrency", "1"],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    worker_group = None
    try:
        for line in demo.stdout:
            if line.startswith("Worker started (process group "):
                worker_group = int(line.split("group ")[1].rstrip(").\n"))
            if "Press Ctrl-C to stop" in line:
                break
        assert worker_group, "the demo did not say it started its worker"
        for _ in range(100):
            try:
                urllib.request.urlopen("http://127.0.0.1:8797/accounts/login/", timeout=2)
                break
            except OSError:
                time.sleep(0.3)
        os.killpg(worker_group, 0)  # the worker runs
        demo.send_signal(15)
        demo.wait(timeout=60)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            try:
                os.killpg(worker_group, 0)
            except ProcessLookupError:
                break
            time.sleep(0.2)
        else:
            pytest.fail(f"the worker's process group {worker_group} outlived the demo")
    finally:
        if demo.poll() is None:
            demo.kill()
        if worker_group:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(worker_group, 9)
