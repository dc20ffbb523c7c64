"""Build the demo project, render its clips with a real Celery worker, and serve the site."""

import contextlib
import json
import os
import secrets
import signal
import subprocess
import sys
import time
from pathlib import Path

from django.conf import settings
from django.contrib.auth import get_user_model
from django.contrib.auth.models import Group
from django.core.management import call_command
from django.core.management.base import BaseCommand

from annotation.access.roles import PROJECT_MANAGER
from annotation.access.tenancy import project_role_grant
from annotation.core.jobs import enqueue_now
from annotation.models import Clip, Membership, Project
from config.celery import ALL_QUEUES, TASK_CLIP_RENDER
from frontend.demo import DEMO_PROJECT_NAME, demo_project_build, demo_work_build

PM_USERNAME = "pm"


class Command(BaseCommand):
    help = "Set up the demo (project, trajectories, rendered clips, PM login) and serve it until Ctrl-C."

    def add_arguments(self, parser):
        parser.add_argument("--addr", default=os.environ.get("DEMO_ADDR", "127.0.0.1"))
        parser.add_argument("--port", type=int, default=int(os.environ.get("DEMO_PORT", "8000")))
        parser.add_argument("--no-serve", action="store_true", help="set up and render, then exit")
        parser.add_argument("--concurrency", type=int, default=2, help="render worker processes")
        parser.add_argument(
            "--no-build",
            action="store_true",
            help="build and render nothing: start the worker and serve what var/ holds",
        )

    def handle(self, *args, **opts):
        # SIGTERM (a process manager, `timeout`) ends the demo as Ctrl-C does: through the
        # finally below, which stops the worker, so no worker is left running orphaned.
        signal.signal(signal.SIGTERM, _exit_on_signal)
        call_command("migrate", interactive=False, verbosity=0)
        self.stdout.write("Database migrated.")
        project = None if opts["no_build"] else demo_project_build(log=self.stdout.write)
        username, password = self._pm_login()
        worker = self._start_worker(opts["concurrency"])
        try:
            invite = None
            if project is not None:
                self._requeue_unfinished(project)
                self._wait_for_clips(project, worker)
                invite = demo_work_build(project=project, log=self.stdout.write)
            if opts["no_serve"]:
                return
            url = f"http://{opts['addr']}:{opts['port']}/"
            self.stdout.write(self.style.SUCCESS("\nClipwise demo is ready."))
            self.stdout.write(f"  Site:      {url}")
            if project is not None:
                self.stdout.write(f"  Project:   {url}projects/{project.pk}/")
            self.stdout.write(f"  Admin:     {url}admin/")
            self.stdout.write(f"  PM login:  {username} / {password}")
            if invite:
                self.stdout.write(f"  Annotators sign up at {url}join/{invite}/ (then take the 20-item test and label)")
            self.stdout.write("Press Ctrl-C to stop.\n")
            call_command("runserver", f"{opts['addr']}:{opts['port']}", use_reloader=False, use_threading=True)
        finally:
            self._stop_worker(worker)

    def _pm_login(self) -> tuple[str, str]:
        """Create the PM account once; its password is kept in var/ and reused."""
        creds_file = Path(settings.VAR_DIR) / "demo-credentials.json"
        User = get_user_model()
        user = User.objects.filter(username=PM_USERNAME).first()
        creds = json.loads(creds_file.read_text()) if creds_file.exists() else {}
        if user is None or creds.get("username") != PM_USERNAME:
            password = secrets.token_urlsafe(9)
            user = user or User(username=PM_USERNAME, email="pm@example.org")
            user.is_staff = True
            user.set_password(password)
            user.save()
            creds = {"username": PM_USERNAME, "password": password}
            creds_file.write_text(json.dumps(creds))
            creds_file.chmod(0o600)
        user.groups.add(Group.objects.get(name=PROJECT_MANAGER))
        for project in Project.objects.filter(name=DEMO_PROJECT_NAME):  # the demo PM runs the demo project
            project_role_grant(project=project, user=user, role=Membership.Role.PM)
        return creds["username"], creds["password"]

    def _start_worker(self, concurrency: int) -> subprocess.Popen:
        log_path = Path(settings.VAR_DIR) / "worker.log"
        self.stdout.write(f"Starting a Celery worker (queues default, render, train; log in {log_path}).")
        env = {**os.environ, "DJANGO_SETTINGS_MODULE": os.environ.get("DJANGO_SETTINGS_MODULE", "config.settings.dev")}
        env.setdefault("MUJOCO_GL", "egl")
        log = open(log_path, "ab")  # noqa: SIM115 (kept open for the worker's lifetime)
        worker = subprocess.Popen(
            [sys.executable, "-m", "celery", "-A", "config", "worker", "-Q", ",".join(ALL_QUEUES),
             "-c", str(concurrency), "--loglevel", "INFO", "-n", "demo@%h"],
            stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True,
        )  # fmt: skip
        self.stdout.write(f"Worker started (process group {worker.pid}).")
        self.stdout.flush()
        return worker

    def _stop_worker(self, worker: subprocess.Popen) -> None:
        """Stop the worker and its pool: a warm shutdown, then SIGKILL for whatever of its group is left."""
        self.stdout.write("Stopping the worker.")
        if worker.poll() is None:
            worker.terminate()  # warm shutdown: the worker stops its own pool
            with contextlib.suppress(subprocess.TimeoutExpired):
                worker.wait(timeout=20)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(worker.pid, signal.SIGKILL)  # pool children that outlived their parent
        worker.wait()

    def _requeue_unfinished(self, project: Project) -> None:
        """Queue every clip that is not ready: the render task skips what is already done."""
        ids = list(
            Clip.objects.filter(segment__project=project).exclude(status=Clip.Status.READY).values_list("pk", flat=True)
        )
        Clip.objects.filter(pk__in=ids, status=Clip.Status.FAILED).update(status=Clip.Status.PENDING, error="")
        for clip_id in ids:
            enqueue_now(TASK_CLIP_RENDER, clip_id)

    def _wait_for_clips(self, project: Project, worker: subprocess.Popen) -> None:
        started = time.monotonic()
        last_print = 0.0
        while True:
            qs = Clip.objects.filter(segment__project=project)
            total = qs.count()
            ready = qs.filter(status=Clip.Status.READY).count()
            failed = qs.filter(status=Clip.Status.FAILED, attempts__gte=settings.CLIPWISE_RENDER_MAX_ATTEMPTS).count()
            done = ready + failed >= total
            elapsed = time.monotonic() - started
            if done or elapsed - last_print >= 5:
                bar = "#" * round(20 * ready / max(total, 1))
                self.stdout.write(
                    f"  Rendering clips [{bar:<20}] {ready}/{total} ready"
                    + (f", {failed} failed" if failed else "")
                    + f"  ({elapsed:.0f} s)"
                )
                last_print = elapsed
            if done:
                break
            if worker.poll() is not None:
                raise SystemExit(f"The render worker exited (code {worker.returncode}); see var/worker.log.")
            time.sleep(1.0)
        if failed:
            self.stdout.write(self.style.WARNING(f"{failed} clips failed; their errors are in the admin (Clips)."))


def _exit_on_signal(signum, frame) -> None:
    """Leave the command as Ctrl-C does, so its finally stops the worker."""
    raise SystemExit(128 + signum)


__all__ = ["Command", "DEMO_PROJECT_NAME"]
