"""No shared disk: render worker, train worker and web each on an empty directory of their own, sharing only
PostgreSQL, a broker and an S3-compatible object store (moto's standalone server).

A clip the render worker renders, an export the default worker builds and a bundle the train
worker writes are uploaded to the bucket; the web process (another empty directory) serves each
to the one person who may have it through Django's check (annotators' clip media sent by Django
itself, downloads and staff's clip views through a short-lived presigned redirect), and refuses
everyone else (anonymous, another annotator, an annotator asking for PM downloads).
Nothing is written to any process's MEDIA_ROOT.
"""

import hashlib
import os
import signal
import socket
import subprocess
import sys
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np
import pytest
import requests
from django.conf import settings
from own_services import MotoS3, OwnRabbitVhost, OwnRedis, free_port, point_app_at, signed_in_http

from annotation.access.roles import ANNOTATOR, ML_ENGINEER, PROJECT_MANAGER
from annotation.access.tokens import token_create
from annotation.datasets.exports import export_create
from annotation.datasets.filters import DatasetFilters
from annotation.labeling.pairs import pair_create, pairs_sample
from annotation.media.trajectories import trajectory_rollout
from annotation.models import Assignment, Clip, DatasetExport, Segment
from clipwise_client import Client as ApiClient
from config.settings.base import s3_media_storages
from reward_models.models import RewardModelRun
from reward_models.services.runs import run_start

from factories import make_oracle_preferences, make_project, make_qualified, make_user, mark_clips_ready, wait_until

ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = Path(os.environ.get("TEST_ARTIFACTS", ROOT / "test-artifacts"))
pytestmark = [pytest.mark.django_db(transaction=True), pytest.mark.slow]


@pytest.fixture(scope="module")
def s3():
    """moto's S3 server with an empty private bucket."""
    server = MotoS3()
    server.start()
    yield server
    server.stop()


class Hosts:
    """The render worker, the train (and default) worker and the web process, each on its own empty MEDIA_ROOT."""

    def __init__(self, s3: MotoS3, broker: OwnRedis | OwnRabbitVhost, tmp: Path) -> None:
        db = settings.DATABASES["default"]
        self.tmp = tmp
        self.env = {
            **os.environ,
            **s3.env,
            "DJANGO_SETTINGS_MODULE": "config.settings.test",
            "DATABASE_URL": f"postgres://{db['USER']}@{db['HOST'] or '127.0.0.1'}:{db['PORT'] or 5432}/{db['NAME']}",
            "CELERY_BROKER_URL": broker.url,
            "CELERY_RESULT_BACKEND": "",
            "CLIPWISE_CACHE_URL": settings.CACHES["default"]["LOCATION"],
            "CLIPWISE_TEST_CACHE_PREFIX": settings.CACHES["default"]["KEY_PREFIX"],
            "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
            "CLIPWISE_TRAIN_THREADS": "1",
        }
        self.procs: list[subprocess.Popen] = []
        self.media: dict[str, Path] = {}
        self.web = ""

    def _start(self, role: str, args: list[str]) -> subprocess.Popen:
        media = self.tmp / f"{role}-media"
        media.mkdir()
        self.media[role] = media
        log = open(self.tmp / f"{role}.log", "wb")  # noqa: SIM115
        proc = subprocess.Popen(
            [sys.executable, "-m", *args], cwd=ROOT, env={**self.env, "CLIPWISE_TEST_MEDIA_ROOT": str(media)},
            stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
        )  # fmt: skip
        self.procs.append(proc)
        return proc

    def start(self) -> None:
        from config.celery import app

        names = {}
        for role, queues in (("render", "render"), ("train", "default,quality,train")):
            names[role] = f"s3{role}-{os.getpid()}"
            self._start(role, ["celery", "-A", "config", "worker", "-Q", queues, "-c", "1", "--loglevel", "INFO",
                               "-n", f"{names[role]}@%h", "--without-mingle", "--without-gossip"])  # fmt: skip
        # The web host serves its own static files (whitenoise, as in production) from a collected copy.
        static = self.tmp / "web-static"
        subprocess.run([sys.executable, "manage.py", "collectstatic", "--noinput", "-v", "0"], cwd=ROOT,
                       env={**self.env, "STATIC_ROOT": str(static)}, check=True, capture_output=True)  # fmt: skip
        self.env["STATIC_ROOT"] = str(static)
        port = free_port()
        web = self._start("web", ["gunicorn", "config.wsgi", "-w", "1", "-b", f"127.0.0.1:{port}"])
        self.web = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 90
        for role, name in names.items():
            while not app.control.ping(timeout=0.5, destination=[f"{name}@{socket.gethostname()}"]):
                assert time.monotonic() < deadline, f"the {role} worker did not start:\n{self.logs()}"
        while True:
            assert web.poll() is None and time.monotonic() < deadline, f"the web process did not start:\n{self.logs()}"
            try:
                requests.get(f"{self.web}/accounts/login/", timeout=5)
                break
            except (requests.ConnectionError, requests.Timeout):  # not up yet, or busy starting
                time.sleep(0.3)

    def logs(self) -> str:
        return "\n".join(
            f"--- {p.name}\n{p.read_text(errors='replace')[-3000:]}" for p in sorted(self.tmp.glob("*.log"))
        )

    def files_on_disk(self) -> dict[str, list[str]]:
        """Whatever any host wrote to its MEDIA_ROOT (must stay nothing)."""
        return {role: [str(p) for p in media.rglob("*") if p.is_file()] for role, media in self.media.items()}

    def idle(self) -> None:
        """Wait until no task runs (a test's last task must not touch the next test's rows)."""
        from config.celery import app

        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and any((app.control.inspect(timeout=0.5).active() or {}).values()):
            time.sleep(0.3)

    def stop(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)
        for proc in self.procs:
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)


@pytest.fixture(scope="module", params=["redis", "rabbitmq"])
def broker(request, django_db_setup):
    """The hosts' broker, of this module's own: a Redis server, then a vhost on the machine's RabbitMQ.

    Every test here runs on each: the render, train and default queues on other hosts with only the
    broker, PostgreSQL and the object store in common, whichever broker it is.
    """
    own = OwnRedis(free_port()) if request.param == "redis" else OwnRabbitVhost()
    own.start()
    point_app_at(own.url)
    yield own
    point_app_at(settings.CELERY_BROKER_URL)
    if request.param == "rabbitmq":  # the workers really took their queues from RabbitMQ
        assert {"render", "train", "default", "quality"} <= own.queues(), own.queues()
    own.stop()


@pytest.fixture(scope="module")
def hosts(s3, broker, tmp_path_factory):
    pool = Hosts(s3, broker, tmp_path_factory.mktemp("hosts"))
    try:
        pool.start()
        yield pool
    finally:
        pool.stop()


@pytest.fixture
def on_s3(s3, hosts, settings, tmp_path):
    """This test process on the same bucket, with an empty MEDIA_ROOT of its own too."""
    settings.STORAGES = {**settings.STORAGES, **s3_media_storages(s3.env)}
    settings.MEDIA_ROOT = tmp_path / "test-process-media"
    settings.MEDIA_ROOT.mkdir()
    hosts.media["test process"] = settings.MEDIA_ROOT
    yield hosts
    hosts.idle()
    assert hosts.files_on_disk() == {role: [] for role in hosts.media}, "a host wrote to its own disk"


def _presigned(s3: MotoS3, response: requests.Response) -> str:
    """The object-store URL a checked view redirected to: on the store, signed, short-lived, never cached."""
    assert response.status_code == 302, (response.status_code, response.text[:300])
    location = response.headers["Location"]
    assert location.startswith(f"{s3.endpoint}/{s3.BUCKET}/"), location
    assert "X-Amz-Signature=" in location and "X-Amz-Expires=120" in location
    assert response.headers["Cache-Control"] == "no-store"
    return location


def _refused(response: requests.Response) -> bool:
    if response.status_code == 302:  # a page gate sends visitors to the sign-in page, not to the file
        return "/accounts/login/" in response.headers["Location"]
    return response.status_code in (401, 403, 404)


def test_a_clip_rendered_on_the_render_host_is_served_by_the_web_host_to_its_annotator_only(on_s3, s3):
    project = make_project(render_width=64, render_height=64)
    trajectory_rollout(project=project, policy="random", steps=60, seed=0)  # its npz goes to the bucket
    segments = list(Segment.objects.filter(project=project).order_by("start"))
    assert len(segments) >= 2
    wait_until(
        lambda: Clip.objects.filter(segment__project=project, status=Clip.Status.READY).count() == len(segments),
        timeout=240, what=lambda: f"the render worker to render every clip\n{on_s3.logs()}",
    )  # fmt: skip
    clip = Clip.objects.get(segment=segments[0])
    keys = s3.keys()
    assert clip.video.name in keys and clip.poster.name in keys and clip.frames.name in keys

    pair_create(project=project, segment_a=segments[0], segment_b=segments[1])
    holder, other = make_user("s3-holder", role=ANNOTATOR), make_user("s3-other", role=ANNOTATOR)
    for user in (holder, other):
        make_qualified(user, project)
    browser = signed_in_http(holder)
    lease = browser.post(f"{on_s3.web}/api/v1/projects/{project.pk}/next-pair", timeout=30)
    assert lease.status_code == 200, lease.text
    sides = lease.json()
    video_url = on_s3.web + sides["left"]["video"]
    assert "clip" not in urlsplit(video_url).path  # the page's URL names no clip
    # Sent by the web host itself: no redirect to the store, whose URL would hold the clip's key (the
    # same in every lease) and whose answer would carry its ETag and Last-Modified.
    left_is_a = Assignment.objects.get(token=sides["assignment"]).left_is_a
    clip = Clip.objects.get(segment=segments[0] if left_is_a else segments[1])  # the left side's clip
    stored = s3.client().get_object(Bucket=s3.BUCKET, Key=clip.video.name)["Body"].read()
    first = browser.get(video_url, headers={"Range": "bytes=0-1023"}, allow_redirects=False, timeout=30)
    video = browser.get(video_url, allow_redirects=False, timeout=30)
    for answer in (first, video):
        assert answer.status_code in (200, 206) and "Location" not in answer.headers, answer.status_code
        assert (
            answer.headers["Content-Type"] == "video/mp4" and answer.headers["Cache-Control"] == "private, max-age=600"
        )
        named = {h for h in answer.headers if h.lower() in ("etag", "last-modified") or h.lower().startswith("x-amz")}
        assert not named, named
        assert clip.video.name not in str(answer.headers)
    assert first.status_code == 206 and first.headers["Content-Range"] == f"bytes 0-1023/{len(stored)}"
    assert first.content == stored[:1024] and video.content == stored and video.content[4:8] == b"ftyp"
    poster = browser.get(on_s3.web + sides["left"]["poster"], allow_redirects=False, timeout=30)
    assert poster.status_code == 200 and poster.headers["Content-Type"] == "image/jpeg"
    assert poster.content == s3.client().get_object(Bucket=s3.BUCKET, Key=clip.poster.name)["Body"].read()
    # A PM's view of the same clip (project and Loop pages) may point at the store: a presigned redirect.
    pm = signed_in_http(make_user("s3-pm", role=PROJECT_MANAGER))
    location = _presigned(
        s3, pm.get(f"{on_s3.web}/projects/{project.pk}/clips/{clip.pk}/video", allow_redirects=False, timeout=30)
    )
    assert requests.get(location, timeout=30).content == stored

    for who, http in {"anonymous": requests.Session(), "another annotator": signed_in_http(other)}.items():
        answer = http.get(video_url, allow_redirects=False, timeout=30)
        assert answer.status_code == 404 and "Location" not in answer.headers, who
    # The bucket is private: the object without the signature opens for nobody.
    assert requests.get(location.split("?", 1)[0], timeout=30).status_code == 403
    # Answered: the lease is over, so are its URLs (no redirect is issued again).
    body = {"assignment": sides["assignment"], "choice": "left", "client_id": str(uuid.uuid4())}
    assert browser.post(f"{on_s3.web}/api/v1/judgements", json=body, timeout=30).status_code == 201
    assert browser.get(video_url, allow_redirects=False, timeout=30).status_code == 404


def _training_project():
    project = make_project(name="Object storage training")
    trajectories = [trajectory_rollout(project=project, policy=p, steps=150, seed=0) for p in ("random", "gait")]
    mark_clips_ready(trajectories)  # training on states needs no pictures: the queued renders return at once
    make_oracle_preferences(project, 60)
    return project


def test_an_export_built_on_the_worker_host_downloads_through_the_web_host_for_pm_and_ml_only(on_s3, s3):
    project = _training_project()
    pm, ml = make_user("s3-pm", role=PROJECT_MANAGER), make_user("s3-ml", role=ML_ENGINEER)
    annotator = make_user("s3-annotator", role=ANNOTATOR)
    make_qualified(annotator, project)
    export = export_create(project=project, user=pm, filters=DatasetFilters())
    wait_until(
        lambda: DatasetExport.objects.get(pk=export.pk).status == DatasetExport.Status.READY,
        timeout=120, what=lambda: f"the worker to build the export\n{on_s3.logs()}",
    )  # fmt: skip
    export.refresh_from_db()
    assert export.file.name in s3.keys("exports/")
    api_url = f"{on_s3.web}/api/v1/exports/{export.pk}/download"
    page_url = f"{on_s3.web}/projects/{project.pk}/exports/{export.pk}/download"
    for http, url in ((signed_in_http(ml), api_url), (signed_in_http(pm), page_url)):
        redirect = http.get(url, allow_redirects=False, timeout=30)
        location = _presigned(s3, redirect)
        got = requests.get(location, timeout=30)
        assert got.status_code == 200 and got.content[:2] == b"PK"
        assert hashlib.sha256(got.content).hexdigest() == export.sha256
        assert got.headers["Content-Disposition"] == f'attachment; filename="clipwise-project-{project.pk}-v1.zip"'
    assert (
        signed_in_http(ml).get(api_url, allow_redirects=False, timeout=30).headers["X-Checksum-SHA256"] == export.sha256
    )
    for who, http in {"anonymous": requests.Session(), "an annotator": signed_in_http(annotator)}.items():
        for url in (api_url, page_url):
            assert _refused(http.get(url, allow_redirects=False, timeout=30)), f"{who} got {url}"


def test_a_bundle_trained_on_the_train_host_downloads_through_the_web_host_for_pm_and_ml_only(on_s3, s3, tmp_path):
    project = _training_project()
    pm, ml = make_user("s3-pm2", role=PROJECT_MANAGER), make_user("s3-ml2", role=ML_ENGINEER)
    annotator = make_user("s3-annotator2", role=ANNOTATOR)
    make_qualified(annotator, project)
    run = run_start(project=project, ensemble_size=1, hyperparameters={"max_epochs": 5, "patience": 5, "seed": 0})
    wait_until(
        lambda: RewardModelRun.objects.get(pk=run.pk).finished, timeout=300,
        what=lambda: f"the train worker to finish the run\n{on_s3.logs()}",
    )  # fmt: skip
    run.refresh_from_db()
    assert run.status == RewardModelRun.Status.SUCCEEDED, run.error
    assert run.bundle_archive in s3.keys("bundles/") and f"{run.bundle_path}/config.json" in s3.keys(run.bundle_path)

    api_url = f"{on_s3.web}/api/v1/runs/{run.pk}/bundle"
    page_url = f"{on_s3.web}/runs/{run.pk}/bundle.zip"
    for http, url in ((signed_in_http(ml), api_url), (signed_in_http(pm), page_url)):
        got = requests.get(_presigned(s3, http.get(url, allow_redirects=False, timeout=30)), timeout=30)
        assert got.status_code == 200 and hashlib.sha256(got.content).hexdigest() == run.bundle_sha256
    # The Python client follows the redirect without its token and checks the checksum on the 302.
    _, secret = token_create(user=ml, name="s3 test")
    directory = ApiClient(on_s3.web, secret).download_bundle(run.pk, tmp_path / "bundle")
    assert (directory / "config.json").is_file() and (directory / "model.safetensors").is_file()
    for who, http in {"anonymous": requests.Session(), "an annotator": signed_in_http(annotator)}.items():
        for url in (api_url, page_url):
            assert _refused(http.get(url, allow_redirects=False, timeout=30)), f"{who} got {url}"


@pytest.mark.browser
def test_in_chromium_the_label_page_plays_its_clips_stored_on_the_object_store_under_the_csp(on_s3, s3, monkeypatch):
    from playwright.sync_api import sync_playwright

    monkeypatch.setenv("DJANGO_ALLOW_ASYNC_UNSAFE", "true")  # ORM calls beside Playwright's event loop
    project = make_project(name="Object storage label page", render_width=64, render_height=64)
    for policy, seed in (("gait", 0), ("random", 1)):
        trajectory_rollout(project=project, policy=policy, steps=60, seed=seed)
    wait_until(
        lambda: Clip.objects.filter(segment__project=project, status=Clip.Status.READY).count() == 4,
        timeout=240, what=lambda: f"the render worker to render 4 clips\n{on_s3.logs()}",
    )  # fmt: skip
    pairs_sample(project=project, n=2, rng=np.random.default_rng(0))
    make_qualified(make_user("s3-viewer", role=ANNOTATOR), project)

    def browse():
        """Playwright's sync API in a thread of its own: an earlier browser test may have left an asyncio loop
        running in this one, where the sync API refuses to start."""
        with sync_playwright() as pw:
            browser = pw.chromium.launch(
                executable_path=os.environ.get("CHROMIUM", "/usr/bin/chromium"), headless=True,
                args=["--no-sandbox", "--disable-gpu", "--autoplay-policy=no-user-gesture-required"],
            )  # fmt: skip
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            blocked, from_store = [], []
            page.on("console", lambda m: blocked.append(m.text) if "Content Security Policy" in m.text else None)
            page.on("response", lambda r: from_store.append(r.status) if r.url.startswith(s3.endpoint) else None)
            page.goto(f"{on_s3.web}/accounts/login/")
            page.fill("input[name=username]", "s3-viewer")
            page.fill("input[name=password]", "test-pass-123")
            with page.expect_navigation():
                page.click("button[type=submit]")
            page.goto(f"{on_s3.web}/projects/{project.pk}/label/")
            page.wait_for_selector("[data-pair-player][data-state=ready]", timeout=30_000)
            page.wait_for_function(
                "() => [...document.querySelectorAll('[data-pair-player] video')].every(v => v.currentTime > 0.3)",
                timeout=20_000,
            )
            srcs = page.locator("[data-pair-player] video").evaluate_all("vs => vs.map(v => v.currentSrc)")
            ARTIFACTS.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(ARTIFACTS / "object_storage_label.png"))
            browser.close()
        return srcs, from_store, blocked

    with ThreadPoolExecutor(max_workers=1) as pool:
        srcs, from_store, blocked = pool.submit(browse).result()
    assert all(urlsplit(s).path.startswith("/m/") for s in srcs), srcs  # the page holds only checked URLs
    assert not from_store, from_store  # every byte came from the web host: the store's URLs never reach the page
    assert not blocked, blocked
