"""Versions of what a project produces are never handed out twice: exports (a locked counter), runs and bundles.

Regression for issue 16: deleting export v2 made the next export v2 again, so two different files
went out under one name.
"""

import threading

import pytest
from django.db import close_old_connections, connection

from annotation.datasets.exports import export_create
from annotation.datasets.filters import DatasetFilters
from annotation.models import DatasetExport, ExportCounter
from reward_models.models import RewardModelRun
from reward_models.services.bundles import bundle_store

from factories import make_project


def test_a_deleted_export_version_is_never_made_again(db):
    project = make_project()
    v1, v2 = (export_create(project=project, user=None, filters=DatasetFilters()) for _ in range(2))
    assert (v1.version, v2.version) == (1, 2)
    v2.delete()
    assert export_create(project=project, user=None, filters=DatasetFilters()).version == 3
    v1.delete()
    assert export_create(project=project, user=None, filters=DatasetFilters()).version == 4
    # Projects are counted apart.
    assert export_create(project=make_project(), user=None, filters=DatasetFilters()).version == 1


def test_a_project_that_exported_before_the_counter_continues_after_its_highest_version(db):
    project = make_project()
    for version in (1, 2, 7):  # rows made before the counter existed (the migration adds none)
        DatasetExport.objects.create(project=project, version=version, snapshot_at="2026-01-01T00:00Z")
    assert not ExportCounter.objects.filter(project=project).exists()
    assert export_create(project=project, user=None, filters=DatasetFilters()).version == 8


@pytest.mark.django_db(transaction=True)
def test_exports_made_at_once_get_distinct_versions():
    project = make_project()
    export_create(project=project, user=None, filters=DatasetFilters()).delete()  # v1 used and gone
    n = 4
    barrier = threading.Barrier(n)
    versions: list[int] = []
    errors: list[BaseException] = []

    def make():
        try:
            barrier.wait(timeout=10)
            versions.append(export_create(project=project, user=None, filters=DatasetFilters()).version)
        except BaseException as exc:  # noqa: BLE001 - reported below
            errors.append(exc)
        finally:
            close_old_connections()
            connection.close()

    threads = [threading.Thread(target=make) for _ in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=30)
    assert not errors, errors
    assert sorted(versions) == [2, 3, 4, 5]
    assert ExportCounter.objects.get(project=project).last_version == 5


def test_run_ids_and_bundle_directories_are_not_reused(db, tmp_path):
    """Runs are numbered by PostgreSQL's sequence and each stored bundle gets a prefix with a random part."""
    (tmp_path / "card.json").write_text("{}")
    project = make_project()
    first = RewardModelRun.objects.create(project=project)
    first_id, first_prefix = first.pk, bundle_store(run=first, directory=tmp_path)["bundle_path"]
    first.delete()
    second = RewardModelRun.objects.create(project=project)
    assert second.pk > first_id
    assert bundle_store(run=second, directory=tmp_path)["bundle_path"] != first_prefix
