"""Re-render a project's clips whose files still give their size away (rendered before constant-bit-rate padding)."""

from django.core.management.base import BaseCommand

from annotation.management.projects import project_from_ref
from annotation.media.clips import project_clips_pad


class Command(BaseCommand):
    help = (
        "Re-render a project's ready clips whose video or poster is not at the constant padded size of the "
        "project's render settings (clips rendered before padding, or at older settings), swapping the files in "
        "place: the clips stay ready and keep being served. Run it where clips can be rendered (MUJOCO_GL=egl)."
    )

    def add_arguments(self, parser):
        parser.add_argument("project", help="project id or exact name")
        parser.add_argument("--all", action="store_true", help="re-render every ready clip, padded or not")
        parser.add_argument("--dry-run", action="store_true", help="only list the clips that would be rendered again")

    def handle(self, *args, **opts):
        project = project_from_ref(opts["project"])
        log = self.stdout.write if opts["verbosity"] > 1 or opts["dry_run"] else (lambda _: None)
        checked, due = project_clips_pad(project=project, everything=opts["all"], dry_run=opts["dry_run"], log=log)
        verb = "would be rendered again" if opts["dry_run"] else "rendered again"
        self.stdout.write(f"{project.name}: {checked} ready clips checked, {due} {verb}.")
