"""Time one checkout's quality refresh on the database that `bench/dashboard.py --keep-db` left.

    .venv/bin/python bench/quality_refresh.py [CHECKOUT]     # default: this checkout

Imports Clipwise from CHECKOUT (another commit's worktree, to compare before and after on the same
data in the same sitting) and, for a majority-vote and then a Dawid-Skene project, runs
`quality_snapshot_refresh(force=True)` once (which puts the preferences in that method's outcomes),
then twice more, timed. Prints the best and both times, and the process's peak RSS. The project is
left a majority-vote one. Only 127.0.0.1 is contacted. Results: bench/RESULTS.md, "dashboard".
"""

import os
import resource
import sys
import time
from pathlib import Path

root = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).resolve().parent.parent).resolve()
sys.path.insert(0, str(root))
os.chdir(root)
os.environ.update(
    {
        "DJANGO_SETTINGS_MODULE": "config.settings.dev",
        "DATABASE_URL": "postgres://postgres@127.0.0.1:5432/clipwise_bench_dashboard",
        "DEBUG": "0",
        "CELERY_BROKER_URL": os.environ.get("BENCH_BROKER_URL", "redis://127.0.0.1:6379/12"),
        "LOG_LEVEL": "WARNING",
    }
)
import django  # noqa: E402

django.setup()
from django.core.cache import cache  # noqa: E402

from annotation.models import Project  # noqa: E402
from annotation.quality.snapshot import quality_snapshot_refresh  # noqa: E402

project = Project.objects.get(name="Dashboard bench")
print(f"code from {root}")
for method in ("majority", "dawid_skene"):
    project.aggregation_method = method
    project.save(update_fields=["aggregation_method"])
    try:
        quality_snapshot_refresh(project=project, force=True)
    except Exception as exc:  # noqa: BLE001 - an old commit may fail at this size: say so
        print(f"{method:12s} refresh FAILED: {type(exc).__name__}: {str(exc)[:160]}")
        continue
    times, rounds = [], []
    for _ in range(2):
        t0 = time.perf_counter()
        snapshot = quality_snapshot_refresh(project=project, force=True)
        times.append(time.perf_counter() - t0)
        rounds.append(snapshot.data["methods"]["iterations"])
    print(f"{method:12s} refresh best {min(times):6.2f} s  ({', '.join(f'{t:.2f}' for t in times)}), "
          f"Dawid-Skene rounds {rounds}")  # fmt: skip
    if method == "dawid_skene":  # once more without the last fit to start from (a commit that keeps one)
        cache.delete(f"quality:crowd-start:{project.pk}")
        t0 = time.perf_counter()
        snapshot = quality_snapshot_refresh(project=project, force=True)
        print(f"{method:12s} refresh from the vote shares {time.perf_counter() - t0:6.2f} s, "
              f"Dawid-Skene rounds {snapshot.data['methods']['iterations']}")  # fmt: skip
project.aggregation_method = "majority"
project.save(update_fields=["aggregation_method"])
quality_snapshot_refresh(project=project, force=True)
print(f"peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024} MB")
