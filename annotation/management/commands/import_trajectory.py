"""Upload a trajectory .npz into a project, with the same validation as the admin and the API."""

from django.core.management.base import BaseCommand, CommandError

from annotation.core.errors import ClipwiseError
from annotation.management.projects import project_from_ref
from annotation.media.trajectories import trajectory_create_from_upload
from annotation.models import Trajectory


class Command(BaseCommand):
    help = "Validate and store a trajectory .npz (qpos, qvel, actions, observations; optional rewards, successes)."

    def add_arguments(self, parser):
        parser.add_argument("project", help="project id or exact name")
        parser.add_argument("path", help="path of the .npz file")
        parser.add_argument("--source", default=Trajectory.Source.UPLOAD, choices=Trajectory.Source.values)
        parser.add_argument("--policy-name", default="")
        parser.add_argument("--training-step", type=int, default=None)
        parser.add_argument(
            "--accept-warnings", action="store_true", help="store it even if its states look implausible"
        )

    def handle(self, *args, **opts):
        project = project_from_ref(opts["project"])
        try:
            with open(opts["path"], "rb") as fh:
                trajectory = trajectory_create_from_upload(
                    project=project,
                    fileobj=fh,
                    source=opts["source"],
                    policy_name=opts["policy_name"],
                    training_step=opts["training_step"],
                    accept_warnings=opts["accept_warnings"],
                )
        except FileNotFoundError as exc:
            raise CommandError(f"No such file: {opts['path']}") from exc
        except ClipwiseError as exc:
            raise CommandError(f"Refused, nothing stored: {exc.message}") from exc
        self.stdout.write(
            self.style.SUCCESS(
                f"Stored trajectory {trajectory.pk}: {trajectory.length} steps, {trajectory.segments.count()} segments queued for rendering."
            )
        )
