"""A backup restores: pg_dump of the test database, pg_restore into a scratch database, the same counts and checksums.

Regression for issue 16: there was no backup or restore procedure. This runs the documented
commands (docs/OPERATIONS.md, "Backup and restore") with the real pg_dump and pg_restore.
"""

import hashlib
import json
import uuid
from pathlib import Path

import psycopg
import pytest
from django.core.management import CommandError, call_command
from django.db import connection

from annotation.access.roles import ANNOTATOR, PROJECT_MANAGER
from annotation.labeling.voiding import judgement_void
from annotation.management.backups import MANIFEST_FILE, Database
from annotation.models import Judgement

from factories import make_judged_pairs, make_project, make_ready_segments, make_user

pytestmark = pytest.mark.django_db(transaction=True)  # pg_dump sees committed rows only

JUDGEMENTS_MD5 = (
    "SELECT count(*), md5(string_agg(concat_ws('|', id, pair_id, annotator_id, choice, left_is_a, created_at), ','"
    " ORDER BY id)) FROM annotation_judgement"
)


def _figures(cur) -> dict:
    cur.execute("SET TIME ZONE 'UTC'")
    cur.execute(JUDGEMENTS_MD5)
    judgements = cur.fetchone()
    cur.execute("SELECT count(*), md5(string_agg(reason, ',' ORDER BY id)) FROM annotation_judgementvoid")
    voids = cur.fetchone()
    cur.execute("SELECT count(*) FROM auditlog_logentry")
    audit = cur.fetchone()
    cur.execute("SELECT count(*), sum(votes) FROM annotation_pair")
    pairs = cur.fetchone()
    return {"judgements": judgements, "voids": voids, "audit": audit, "pairs": pairs}


def _media(root: Path) -> dict[str, str]:
    return {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in root.rglob("*")
        if p.is_file()
    }


@pytest.fixture
def scratch_db():
    """A database name to restore into, dropped afterwards."""
    live = Database.default()
    name = f"{live.name}_restore_{uuid.uuid4().hex[:8]}"
    target = Database(name=name, user=live.user, password=live.password, host=live.host, port=live.port)
    yield target
    with live.connect(dbname="postgres") as conn:
        conn.execute(psycopg.sql.SQL("DROP DATABASE IF EXISTS {} WITH (FORCE)").format(psycopg.sql.Identifier(name)))


def _url(db: Database) -> str:
    return f"postgres://{db.user or 'postgres'}@{db.host or '127.0.0.1'}:{db.port or 5432}/{db.name}"


def test_a_backup_restores_into_a_scratch_database_with_the_same_counts_checksums_and_media(
    tmp_path, settings, scratch_db
):
    settings.MEDIA_ROOT = tmp_path / "media"
    project = make_project()
    segments = make_ready_segments(project, 4)  # a stored trajectory file under MEDIA_ROOT
    people = [make_user(f"b{i}{uuid.uuid4().hex[:5]}", role=ANNOTATOR) for i in range(3)]
    pairs = make_judged_pairs(project, segments, [[(p, "a") for p in people], [(people[0], "b"), (people[1], "b")]])
    pm = make_user(f"pm{uuid.uuid4().hex[:5]}", role=PROJECT_MANAGER)
    judgement_void(judgement_id=Judgement.objects.filter(pair=pairs[0]).first().pk, author=pm, reason="Backup test.")
    clip_file = Path(settings.MEDIA_ROOT) / "clips" / "poster.jpg"
    clip_file.parent.mkdir(parents=True, exist_ok=True)
    clip_file.write_bytes(bytes(range(256)) * 64)

    call_command("backup", str(tmp_path / "backups"))
    (folder,) = (tmp_path / "backups").iterdir()
    assert {p.name for p in folder.iterdir()} == {"database.dump", "media.tar", MANIFEST_FILE}
    manifest = json.loads((folder / MANIFEST_FILE).read_text())
    assert manifest["tables"]["annotation_judgement"]["rows"] == 5
    assert manifest["tables"]["annotation_judgementvoid"]["rows"] == 1

    restored_media = tmp_path / "restored-media"
    call_command(
        "restore", str(folder), "--database-url", _url(scratch_db), "--create", "--media-root", str(restored_media)
    )

    # Independently of the command's own check: the same rows, the same ordered judgements, the same files.
    with connection.cursor() as cur:
        live = _figures(cur)
    with scratch_db.connect() as conn, conn.cursor() as cur:
        restored = _figures(cur)
        cur.execute("SELECT count(*) FROM pg_trigger WHERE tgname = 'judgement_append_only'")
        (triggers,) = cur.fetchone()
    assert restored == live
    assert live["judgements"][0] == 5 and live["voids"][0] == 1 and live["pairs"][1] == 4  # 5 judgements, 1 voided
    assert triggers == 1  # the restored database still refuses to rewrite history
    assert _media(restored_media) == _media(Path(settings.MEDIA_ROOT)) != {}


def test_a_restore_that_does_not_match_its_manifest_fails_and_says_where(tmp_path, settings, scratch_db):
    settings.MEDIA_ROOT = tmp_path / "media"
    (tmp_path / "media").mkdir()
    (tmp_path / "media" / "a.bin").write_bytes(b"one")
    make_project()
    call_command("backup", str(tmp_path / "backups"))
    (folder,) = (tmp_path / "backups").iterdir()
    manifest = json.loads((folder / MANIFEST_FILE).read_text())
    manifest["tables"]["annotation_project"]["rows"] += 1
    manifest["media"]["a.bin"] = "0" * 64
    (folder / MANIFEST_FILE).write_text(json.dumps(manifest))
    with pytest.raises(CommandError) as failed:
        call_command(
            "restore", str(folder), "--database-url", _url(scratch_db), "--create",
            "--media-root", str(tmp_path / "restored"),
        )  # fmt: skip
    assert "table annotation_project" in str(failed.value) and "media a.bin: different content" in str(failed.value)
