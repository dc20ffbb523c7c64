"""Backups: a pg_dump of the database, then a copy of the media folder, with a manifest to check a restore against.

Used by `manage.py backup` and `manage.py restore` (docs/OPERATIONS.md, "Backup and restore").
The manifest records, per table of the database, its row count, and for the tables that hold the
history (judgements, voids, preferences, exports, the audit log) an md5 of their rows in order;
and the sha256 of every media file. A restore recomputes them from what it restored.

Order of operations: the database first, then the media. Media files are written before the
rows that name them commit and are never changed afterwards (new renders and exports get new
names), so a media copy taken after the dump holds every file the dump refers to.
"""

import hashlib
import json
import os
import subprocess
import tarfile
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from urllib.parse import unquote, urlsplit

import psycopg
from django.conf import settings
from psycopg import sql

#: Manifest layout; a restore refuses one it does not know.
MANIFEST_VERSION = 1
DUMP_FILE = "database.dump"
MEDIA_FILE = "media.tar"
MANIFEST_FILE = "manifest.json"
#: Tables whose rows are history: their content is checksummed, not only counted.
CHECKSUM_TABLES = (
    "annotation_judgement",
    "annotation_judgementvoid",
    "annotation_preference",
    "annotation_datasetexport",
    "annotation_exportcounter",
    "auditlog_logentry",
)


class BackupError(Exception):
    """A backup or restore step failed; the message says which and why."""


@dataclass(frozen=True)
class Database:
    """libpq connection settings of one database."""

    name: str
    user: str = ""
    password: str = ""
    host: str = ""
    port: str = ""

    @classmethod
    def default(cls) -> "Database":
        """The application's database (settings.DATABASES["default"])."""
        db = settings.DATABASES["default"]
        if db["ENGINE"] != "django.db.backends.postgresql":
            raise BackupError("backup and restore are for PostgreSQL; the SQLite demo is one file under var/ to copy.")
        return cls(
            name=db["NAME"], user=db.get("USER") or "", password=db.get("PASSWORD") or "",
            host=db.get("HOST") or "", port=str(db.get("PORT") or ""),
        )  # fmt: skip

    @classmethod
    def from_url(cls, url: str) -> "Database":
        """A postgres://user:password@host:port/name URL."""
        parts = urlsplit(url)
        if parts.scheme not in ("postgres", "postgresql") or not parts.path.strip("/"):
            raise BackupError(f"{url!r} is not a postgres://user@host:port/name URL.")
        return cls(
            name=unquote(parts.path.strip("/")), user=unquote(parts.username or ""),
            password=unquote(parts.password or ""), host=parts.hostname or "", port=str(parts.port or ""),
        )  # fmt: skip

    def env(self) -> dict[str, str]:
        """The environment pg_dump and pg_restore read (the password never goes on a command line)."""
        env = {**os.environ, "PGDATABASE": self.name}
        for var, value in (("PGUSER", self.user), ("PGPASSWORD", self.password), ("PGHOST", self.host),
                           ("PGPORT", self.port)):  # fmt: skip
            if value:
                env[var] = value
        return env

    def connect(self, dbname: str | None = None) -> psycopg.Connection:
        """An autocommit connection in UTC (the checksums read timestamps as text)."""
        conn = psycopg.connect(
            dbname=dbname or self.name, user=self.user or None, password=self.password or None,
            host=self.host or None, port=self.port or None, autocommit=True,
        )  # fmt: skip
        conn.execute("SET TIME ZONE 'UTC'")
        return conn


def _run(args: list[str], *, env: dict[str, str], what: str) -> None:
    done = subprocess.run(args, env=env, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise BackupError(f"{what} failed (exit {done.returncode}): {done.stderr.strip()[-2000:]}")


def database_figures(db: Database) -> dict[str, dict]:
    """Per table of the public schema: its row count, and for CHECKSUM_TABLES the md5 of its rows in order."""
    figures: dict[str, dict] = {}
    with db.connect() as conn, conn.cursor() as cur:
        cur.execute(
            "SELECT table_name FROM information_schema.tables WHERE table_schema = 'public' "
            "AND table_type = 'BASE TABLE' ORDER BY table_name"
        )
        for (table,) in cur.fetchall():
            ident = sql.Identifier(table)
            cur.execute(sql.SQL("SELECT count(*) FROM {}").format(ident))
            figures[table] = {"rows": cur.fetchone()[0]}
            if table in CHECKSUM_TABLES:
                cur.execute(_checksum_sql(table))
                figures[table]["md5"] = cur.fetchone()[0]
    return figures


def _checksum_sql(table: str) -> sql.Composed:
    key = "project_id" if table == "annotation_exportcounter" else "id"
    return sql.SQL("SELECT md5(coalesce(string_agg(t::text, E'\\n' ORDER BY t.{}), '')) FROM {} t").format(
        sql.Identifier(key), sql.Identifier(table)
    )


def media_figures(root: Path) -> dict[str, str]:
    """sha256 of every file under root, by its path relative to root."""
    out = {}
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        digest = hashlib.sha256()
        with path.open("rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                digest.update(block)
        out[path.relative_to(root).as_posix()] = digest.hexdigest()
    return out


def backup_create(*, dest: Path, media_root: Path | None, db: Database | None = None) -> Path:
    """Dump the database (pg_dump -Fc), then archive the media folder, into a new folder under dest; returns it.

    media_root None leaves the media out (an object store with versioning keeps them; see OPERATIONS.md).
    """
    db = db or Database.default()
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S%fZ")
    folder = Path(dest) / f"clipwise-{stamp}"
    folder.mkdir(parents=True)
    # Figures first, from the same committed state the dump will see a moment later; a restore
    # compares against them. Rows written between the two (a live site) can make a restore count
    # more than the manifest: run the check on a dump of a quiet database, or read it as a lower bound.
    figures = database_figures(db)
    _run(["pg_dump", "--format=custom", "--no-owner", "--no-privileges", f"--file={folder / DUMP_FILE}"],
         env=db.env(), what="pg_dump")  # fmt: skip
    media = {}
    if media_root is not None:
        media_root = Path(media_root)
        media = media_figures(media_root) if media_root.exists() else {}
        with tarfile.open(folder / MEDIA_FILE, "w") as tar:
            for name in media:
                tar.add(media_root / name, arcname=name, recursive=False)
    manifest = {
        "version": MANIFEST_VERSION,
        "created_at": datetime.now(UTC).isoformat(),
        "database": db.name,
        "tables": figures,
        "media": media,
        "media_included": media_root is not None,
    }
    (folder / MANIFEST_FILE).write_text(json.dumps(manifest, indent=1, sort_keys=True))
    return folder


def manifest_read(folder: Path) -> dict:
    """The backup's manifest, checked for its layout."""
    try:
        manifest = json.loads((Path(folder) / MANIFEST_FILE).read_text())
    except (OSError, ValueError) as exc:
        raise BackupError(f"{folder} holds no readable {MANIFEST_FILE}: {exc}") from exc
    if manifest.get("version") != MANIFEST_VERSION:
        raise BackupError(
            f"{folder}: manifest version {manifest.get('version')!r}, this code reads {MANIFEST_VERSION}."
        )
    return manifest


def backup_restore(*, folder: Path, target: Database, media_root: Path | None, create: bool = False) -> list[str]:
    """Restore a backup into the target database (and media folder), then check it; returns the differences found.

    The target must be empty or new (create=True makes it): restoring over a live database is a
    decision for a person (docs/OPERATIONS.md), not a default.
    """
    folder = Path(folder)
    manifest = manifest_read(folder)
    if create:
        with target.connect(dbname="postgres") as conn:
            conn.execute(sql.SQL("CREATE DATABASE {}").format(sql.Identifier(target.name)))
    _run(["pg_restore", "--no-owner", "--no-privileges", "--exit-on-error", f"--dbname={target.name}",
          str(folder / DUMP_FILE)], env=target.env(), what="pg_restore")  # fmt: skip
    if media_root is not None and manifest.get("media_included"):
        media_root = Path(media_root)
        media_root.mkdir(parents=True, exist_ok=True)
        with tarfile.open(folder / MEDIA_FILE) as tar:
            tar.extractall(media_root, filter="data")
    return backup_check(manifest=manifest, target=target, media_root=media_root)


def backup_check(*, manifest: dict, target: Database, media_root: Path | None) -> list[str]:
    """What differs between the manifest and the restored database and media ([] when they match)."""
    problems = []
    restored = database_figures(target)
    for table, expected in sorted(manifest["tables"].items()):
        got = restored.get(table)
        if got is None:
            problems.append(f"table {table} is missing")
        elif got != expected:
            problems.append(f"table {table}: expected {expected}, restored {got}")
    if media_root is not None and manifest.get("media_included"):
        media = media_figures(Path(media_root))
        for name, digest in sorted(manifest["media"].items()):
            if media.get(name) != digest:
                problems.append(f"media {name}: " + ("missing" if name not in media else "different content"))
    return problems
