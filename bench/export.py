"""Dataset export of 100,000 preferences: wall time and peak memory of the worker-side build.

Usage: python bench/export.py [--preferences 100000] [--segments 600] [--formats jsonl,parquet]

Needs PostgreSQL (DATABASE_URL's server, default 127.0.0.1:5432, user postgres). It (re)creates
the database ``clipwise_bench_export`` there, migrates it, and writes one HalfCheetah project
with ``--segments`` segments (one uploaded trajectory, clips marked ready) and
``--preferences`` complete pairs with three judgements each by 20 annotators (slots,
assignments, judgements and majority-vote preferences, inserted in bulk with SQL), then
ANALYZEs the database as autovacuum would.

Then, per format, a fresh process runs ``annotation.datasets.exports.export_build`` (what the
Celery task runs: query, stream the zip to a temp file, sha256, store) on every preference
(``include_incomparable``, so all ``--preferences`` rows go out) twice: once for wall time and
the RSS high-water mark of that process over the build (VmHWM after resetting it; ru_maxrss is
useless here, Linux carries it over from the parent), once under tracemalloc for the peak of
Python allocations. Prints one line per format. Results: bench/RESULTS.md, section "export".
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from unittest import mock

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))
DB_NAME = "clipwise_bench_export"
N_ANNOTATORS = 20


def _env() -> dict[str, str]:
    base = os.environ.get("DATABASE_URL", "postgres://postgres@127.0.0.1:5432/clipwise")
    url = base.rsplit("/", 1)[0] + f"/{DB_NAME}"
    return {
        **os.environ,
        "DATABASE_URL": url,
        "DJANGO_SETTINGS_MODULE": "config.settings.test",
        "CELERY_BROKER_URL": os.environ.get("CELERY_BROKER_URL", "redis://127.0.0.1:6379/15"),
    }


def _recreate_database(url: str) -> None:
    import psycopg

    admin = url.rsplit("/", 1)[0] + "/postgres"
    with psycopg.connect(admin, autocommit=True) as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{DB_NAME}"')
        conn.execute(f'CREATE DATABASE "{DB_NAME}"')


def _setup_django(env: dict[str, str]) -> None:
    os.environ.update(env)
    import django

    django.setup()


def build(n_prefs: int, n_segments: int) -> int:
    """Create the project and its preferences; returns the project id."""
    import numpy as np
    from django.core.management import call_command
    from django.db import connection

    from annotation.models import Project

    from factories import make_ready_segments, make_user

    call_command("migrate", verbosity=0)
    project = Project.objects.create(  # one upload of all the segments: over the default quotas
        name="bench export", environment="HalfCheetah-v5", max_segments_per_upload=n_segments,
        max_segments=max(n_segments, 10_000), max_render_frames_queued=max(n_segments * 45, 36_000),
    )  # fmt: skip
    with mock.patch("annotation.media.segments.enqueue"):  # no renders: clips are marked ready
        segments = make_ready_segments(project, n_segments, seed=1)
    seg_ids = np.array([s.pk for s in segments], dtype=np.int64)
    users = np.array([make_user(f"bench-annotator-{i}").pk for i in range(N_ANNOTATORS)], dtype=np.int64)
    if n_prefs > n_segments * (n_segments - 1) // 2:
        raise SystemExit(f"{n_segments} segments give at most {n_segments * (n_segments - 1) // 2} distinct pairs")
    i = np.arange(n_prefs)
    a_idx = i % n_segments
    b_idx = (a_idx + 1 + i // n_segments) % n_segments
    rng = np.random.default_rng(0)
    # Choices in segment terms: a 60%, b 25%, equal 10%, can't tell 5%.
    choices = rng.choice(np.array(["a", "b", "equal", "cant_tell"]), size=(n_prefs, 3), p=[0.6, 0.25, 0.1, 0.05])
    voters = (i[:, None] * 7 + np.arange(3)[None, :]) % N_ANNOTATORS
    with connection.cursor() as cur:
        cur.execute(
            """INSERT INTO annotation_pair (project_id, segment_a_id, segment_b_id, kind, required_votes, votes, priority,
                                            state, created_at, completed_at)
               SELECT %s, a, b, 'production', 3, 3, 0, 'complete', now(), now()
               FROM unnest(%s::bigint[], %s::bigint[]) AS t(a, b) RETURNING id, segment_a_id, segment_b_id""",
            [project.pk, seg_ids[a_idx].tolist(), seg_ids[b_idx].tolist()],
        )
        by_segments = {(a, b): pid for pid, a, b in cur.fetchall()}
        pair_ids = np.array(
            [by_segments[(a, b)] for a, b in zip(seg_ids[a_idx].tolist(), seg_ids[b_idx].tolist(), strict=True)]
        )
        flat_pairs = np.repeat(pair_ids, 3).tolist()
        numbers = np.tile(np.arange(3), n_prefs).tolist()
        annotators = users[voters].ravel().tolist()
        cur.execute(
            """INSERT INTO annotation_slot (pair_id, number, filled) SELECT p, n, true
               FROM unnest(%s::bigint[], %s::int[]) AS t(p, n) RETURNING id, pair_id, number""",
            [flat_pairs, numbers],
        )
        slot = {(p, n): sid for sid, p, n in cur.fetchall()}
        cur.execute(
            """INSERT INTO annotation_assignment (pair_id, annotator_id, token, left_is_a, state, leased_at, expires_at)
               SELECT p, u, gen_random_uuid(), (n %% 2 = 0), 'submitted', now(), now()
               FROM unnest(%s::bigint[], %s::bigint[], %s::int[]) AS t(p, u, n) RETURNING id, pair_id, annotator_id""",
            [flat_pairs, annotators, numbers],
        )
        assignment = {(p, u): aid for aid, p, u in cur.fetchall()}
        cur.execute(
            """INSERT INTO annotation_judgement (pair_id, slot_id, annotator_id, assignment_id, choice, left_is_a, decision_ms,
                                                 client_id, late, flagged, created_at)
               SELECT p, s, u, a, c, (n %% 2 = 0), 900, gen_random_uuid(), false, false, now()
               FROM unnest(%s::bigint[], %s::bigint[], %s::bigint[], %s::bigint[], %s::text[], %s::int[]) AS t(p, s, u, a, c, n)""",
            [flat_pairs, [slot[(p, n)] for p, n in zip(flat_pairs, numbers, strict=True)], annotators,
             [assignment[(p, u)] for p, u in zip(flat_pairs, annotators, strict=True)], choices.ravel().tolist(), numbers],
        )  # fmt: skip
        outcome, mu, agreement, counts = _majority(choices)
        cur.execute(
            """INSERT INTO annotation_preference (pair_id, outcome, mu_a, votes_a, votes_b, votes_equal, votes_cant_tell,
                                                  agreement, method, created_at)
               SELECT p, o, m, va, vb, ve, vc, g, 'majority', now()
               FROM unnest(%s::bigint[], %s::text[], %s::float8[], %s::int[], %s::int[], %s::int[], %s::int[], %s::float8[])
                    AS t(p, o, m, va, vb, ve, vc, g)""",
            [pair_ids.tolist(), outcome, mu, *[counts[:, k].tolist() for k in range(4)], agreement],
        )
        # Planner statistics, as autovacuum would gather them (the test cluster runs with autovacuum off;
        # without them PostgreSQL joins preferences to pairs by a nested loop over all pairs).
        cur.execute("ANALYZE")
    return project.pk


def _majority(choices):
    import numpy as np

    names = ["a", "b", "equal", "cant_tell"]
    counts = np.stack([(choices == c).sum(axis=1) for c in names], axis=1)
    top = counts.max(axis=1)
    ties = (counts == top[:, None]).sum(axis=1) > 1
    winner = np.array(names)[counts.argmax(axis=1)]
    outcome = np.where(ties, "split", np.where(winner == "cant_tell", "incomparable", winner))
    mu_map = {"a": 1.0, "b": 0.0, "equal": 0.5}
    mu = [mu_map.get(o) for o in outcome.tolist()]
    return outcome.tolist(), mu, (top / 3).tolist(), counts


def _status_kb(key: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1])
    raise KeyError(key)


def _reset_peak_rss() -> int:
    """Reset this process's RSS high-water mark (Linux: clear_refs 5) and return the RSS now, in kB.

    ru_maxrss would not do: Linux keeps it across fork and exec, so it starts at the parent's peak.
    """
    Path("/proc/self/clear_refs").write_text("5")
    return _status_kb("VmRSS")


def _peak_rss() -> int:
    """The RSS high-water mark since the last reset, in kB."""
    return _status_kb("VmHWM")


def measure(project_id: int, fmt: str, traced: bool) -> dict:
    """Run one export build in this (fresh) process and report its cost."""
    import tracemalloc

    from django.utils import timezone

    from annotation.datasets.exports import export_build
    from annotation.datasets.filters import DatasetFilters
    from annotation.models import DatasetExport, Project

    project = Project.objects.get(pk=project_id)
    version = (DatasetExport.objects.filter(project=project).count() or 0) + 1
    # Every preference, split and incomparable ones too: the export holds all --preferences rows.
    filters = DatasetFilters(include_incomparable=True)
    export = DatasetExport.objects.create(
        project=project, version=version, format=fmt, filters=filters.to_json(), snapshot_at=timezone.now()
    )
    rss_before = _reset_peak_rss()
    if traced:
        tracemalloc.start()
    started = time.perf_counter()
    export_build(export_id=export.pk)
    elapsed = time.perf_counter() - started
    peak = tracemalloc.get_traced_memory()[1] if traced else None
    rss_after = _peak_rss()
    export.refresh_from_db()
    result = {
        "format": fmt,
        "seconds": round(elapsed, 2),
        "tracemalloc_peak_mb": None if peak is None else round(peak / 2**20, 1),
        "rss_before_mb": round(rss_before / 1024, 1),
        "rss_max_mb": round(rss_after / 1024, 1),
        "preferences": export.counts["preferences"],
        "segments": export.counts["segments"],
        "file_mb": round(export.size_bytes / 2**20, 1),
    }
    export.file.delete(save=False)
    return result


def _measure_in_subprocess(env, project_id: int, fmt: str, traced: bool) -> dict:
    cmd = [sys.executable, __file__, "--measure", str(project_id), fmt] + (["--traced"] if traced else [])
    out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--preferences", type=int, default=100_000)
    parser.add_argument("--segments", type=int, default=600)
    parser.add_argument("--formats", default="jsonl,parquet")
    parser.add_argument("--measure", nargs=2, metavar=("PROJECT", "FORMAT"), help=argparse.SUPPRESS)
    parser.add_argument("--traced", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    env = _env()
    if args.measure:
        _setup_django(env)
        print(json.dumps(measure(int(args.measure[0]), args.measure[1], args.traced)))
        return
    _recreate_database(env["DATABASE_URL"])
    _setup_django(env)
    started = time.perf_counter()
    project_id = build(args.preferences, args.segments)
    print(f"built {args.preferences} preferences on {args.segments} segments in {time.perf_counter() - started:.1f} s")
    print(f"python {platform.python_version()}, {os.cpu_count()} CPUs, {platform.processor() or platform.machine()}")
    for fmt in args.formats.split(","):
        timed = _measure_in_subprocess(env, project_id, fmt, traced=False)
        traced = _measure_in_subprocess(env, project_id, fmt, traced=True)
        print(
            f"{fmt:8s} {timed['preferences']} preferences, {timed['segments']} segments, {timed['file_mb']} MB zip: "
            f"{timed['seconds']:.2f} s; RSS {timed['rss_before_mb']} -> {timed['rss_max_mb']} MB "
            f"(+{timed['rss_max_mb'] - timed['rss_before_mb']:.1f}); tracemalloc peak {traced['tracemalloc_peak_mb']} MB "
            f"(traced run {traced['seconds']:.2f} s)"
        )


if __name__ == "__main__":
    main()
