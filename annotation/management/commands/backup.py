"""Back up the database (pg_dump -Fc) and then the media folder into a new dated folder, with a manifest."""

from pathlib import Path

from django.conf import settings
from django.core.management.base import BaseCommand, CommandError

from annotation.management.backups import MANIFEST_FILE, BackupError, backup_create


class Command(BaseCommand):
    help = (
        "Write <dest>/clipwise-<UTC time>/ with database.dump (pg_dump custom format), media.tar (the media "
        "folder, taken after the dump) and manifest.json (row counts, checksums of the history tables, media "
        "sha256). Check a backup by restoring it: manage.py restore."
    )

    def add_arguments(self, parser):
        parser.add_argument("dest", help="folder that receives the backup (created if missing)")
        parser.add_argument("--media-root", default=None, help="media folder to archive (default: MEDIA_ROOT)")
        parser.add_argument(
            "--no-media", action="store_true", help="leave the media out (an object store keeps its own versions)"
        )

    def handle(self, *args, **opts):
        media_root = None if opts["no_media"] else Path(opts["media_root"] or settings.MEDIA_ROOT)
        try:
            folder = backup_create(dest=Path(opts["dest"]), media_root=media_root)
        except BackupError as exc:
            raise CommandError(str(exc)) from exc
        self.stdout.write(
            f"Backup written to {folder} (check it by restoring it: manage.py restore {folder} --database-url ... --create)."
        )
        self.stdout.write(f"Manifest: {folder / MANIFEST_FILE}")
