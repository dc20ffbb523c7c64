"""Restore a backup made by `manage.py backup` into a database and a media folder, and check it against its manifest."""

from pathlib import Path

from django.core.management.base import BaseCommand, CommandError

from annotation.management.backups import BackupError, Database, backup_restore


class Command(BaseCommand):
    help = (
        "pg_restore the backup's database.dump into --database-url (a new or empty database; --create makes it), "
        "unpack media.tar into --media-root, then compare row counts, history checksums and media sha256 with "
        "the manifest. Exits non-zero when anything differs."
    )

    def add_arguments(self, parser):
        parser.add_argument("backup", help="a clipwise-<time> folder written by manage.py backup")
        parser.add_argument("--database-url", required=True, help="postgres://user@host:port/name to restore into")
        parser.add_argument("--create", action="store_true", help="create the database first")
        parser.add_argument("--media-root", default=None, help="folder to unpack the media into (omit: no media)")

    def handle(self, *args, **opts):
        try:
            problems = backup_restore(
                folder=Path(opts["backup"]),
                target=Database.from_url(opts["database_url"]),
                media_root=Path(opts["media_root"]) if opts["media_root"] else None,
                create=opts["create"],
            )
        except BackupError as exc:
            raise CommandError(str(exc)) from exc
        if problems:
            raise CommandError("The restore differs from the backup's manifest:\n  " + "\n  ".join(problems))
        self.stdout.write("Restored; row counts, history checksums and media match the manifest.")
