"""The lease when its first window finds nothing: bounded by an index walk, or every open pair sorted? (issue 18)

The lease statement looks at the 16 best candidate pairs; when none has a free slot it can lock,
or the annotator has no work left, a second statement runs. It used to test every open pair and
sort them (2.0-2.4 s at a million pairs); it is now a window of LEASE_WIDE_WINDOW candidates.
On annotate_load's database (--pairs, 20,000 by default) this times pair_next_for, as the API
calls it, for three annotators:

- fresh: nothing seen yet (the first window finds a pair);
- locked: the best 16 pairs' slots held FOR UPDATE by another connection, as leases in flight;
- done: has seen every pair but the last 10 in serving order (the first window walks past all
  the others), then every pair (both statements find nothing: "no pair is waiting");
- scattered: has seen a random 90% of the open pairs, then all but 10 random ones (with the walks
  bounded, the last are found only when the wide statement's random stretch meets one: the
  "served" column counts the runs that got a pair).

    .venv/bin/python bench/lease_fallback.py [--pairs 20000] [--runs 30] [--history-pairs 980000]

--pairs 300000 is issue 18's heavy annotator: a pool of 300,000 open pairs, nearly all judged by
them.

Run it in a checkout of each commit to compare. Uses the database clipwise_bench (BENCH_DB names
another) on 127.0.0.1:5432, dropped at the end. Results: bench/RESULTS.md, section "lease_fallback".
"""

import argparse
import os
import random
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))
DB_NAME = os.environ.get("BENCH_DB", "clipwise_bench")
os.environ.setdefault("DJANGO_SETTINGS_MODULE", "config.settings.dev")
os.environ["DATABASE_URL"] = f"postgres://postgres@127.0.0.1:5432/{DB_NAME}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=20000)
    parser.add_argument("--runs", type=int, default=30)
    parser.add_argument("--history-pairs", type=int, default=0,
                        help="a project with a past first (annotate_load's; 980000: a 1M-pair project)")  # fmt: skip
    parser.add_argument("--history-complete", type=int, default=700_000)
    args = parser.parse_args()
    import annotate_load

    history = None
    if args.history_pairs:
        history = {"n_pairs": args.history_pairs, "n_complete": min(args.history_complete, args.history_pairs),
                   "n_annotators": 5000}  # fmt: skip
    project_id, _ = annotate_load.setup_database(args.pairs, 4, history)
    import psycopg
    from django.db import connection

    from annotation.labeling.leasing import pair_next_for
    from annotation.models import Assignment, Membership, Project, Slot

    project = Project.objects.get(pk=project_id)
    members = Membership.objects.filter(project=project, user__username__startswith="bench").order_by("user_id")
    fresh, locked, done, scattered = (m.user for m in members)  # the history's annotators are "history<n>"
    order = "p.priority DESC, p.kind_rank, p.remaining, p.id"
    with connection.cursor() as cur:
        cur.execute(f"SELECT p.id FROM annotation_pair p WHERE p.project_id = %s AND p.state = 'open' ORDER BY {order}",
                    [project_id])  # fmt: skip
        serving = [r[0] for r in cur.fetchall()]

    def seen(user, pair_ids) -> None:
        """Assignments (submitted, no slot held) on these pairs: the lease's "already shown to them"."""
        with connection.cursor() as cur:
            cur.execute(
                "INSERT INTO annotation_assignment (pair_id, annotator_id, token, left_is_a, state, leased_at, expires_at)"
                " SELECT id, %s, gen_random_uuid(), true, 'submitted', now(), now() FROM unnest(%s::bigint[]) AS id",
                [user.pk, pair_ids],
            )
            cur.execute("ANALYZE annotation_assignment")

    def timed(user, runs: int) -> tuple[list[float], list]:
        times, got = [], []
        for _ in range(runs + 3):
            t0 = time.perf_counter()
            lease = pair_next_for(annotator=user, project=project)
            dt = (time.perf_counter() - t0) * 1000
            got.append(None if lease is None else serving.index(lease.pair_id))
            if lease is not None:  # given back, so that the next lease starts from the same state
                Slot.objects.filter(holder_id=lease.assignment_id).update(holder=None, lease_expires_at=None)
                Assignment.objects.filter(pk=lease.assignment_id).delete()
            times.append(dt)
        return times[3:], got[3:]  # the first runs prepare the statements

    rows = []
    rows.append(("fresh", *timed(fresh, args.runs)))
    params = connection.get_connection_params()
    holder = psycopg.connect(**{k: v for k, v in params.items() if k != "cursor_factory"})
    holder.execute("SELECT id FROM annotation_slot WHERE pair_id = ANY(%s) FOR UPDATE", [serving[:16]])
    rows.append(("locked (best 16 held)", *timed(locked, args.runs)))
    holder.rollback()
    holder.close()
    seen(done, serving[:-10])
    rows.append(("done but the last 10", *timed(done, args.runs)))
    seen(done, serving[-10:])
    rows.append(("done (nothing left)", *timed(done, args.runs)))
    shuffled = random.Random(0).sample(serving, len(serving))
    ninety = len(serving) * 9 // 10
    seen(scattered, shuffled[:ninety])
    rows.append(("seen a random 90%", *timed(scattered, args.runs)))
    seen(scattered, shuffled[ninety:-10])
    rows.append(("seen all but 10 random", *timed(scattered, args.runs)))
    print(f"\npair_next_for, {len(serving):,} open pairs, {args.runs} runs each (ms)")
    print(f"{'annotator':24s} {'median':>8s} {'p99':>8s}  {'served':>7s}  positions in serving order")
    for name, times, got in rows:
        p99 = statistics.quantiles(times, n=100)[98] if len(times) >= 2 else times[0]
        served = sum(g is not None for g in got)
        positions = sorted({g for g in got if g is not None})
        shown = ", ".join(map(str, positions[:5])) + (
            f", ... ({len(positions)} distinct)" if len(positions) > 5 else ""
        )
        print(f"{name:24s} {statistics.median(times):8.2f} {p99:8.2f}  {served:3d}/{len(got):<3d}  {shown or 'none'}")
    connection.close()
    import subprocess

    subprocess.run(["dropdb", "-h", "127.0.0.1", "-U", "postgres", "--if-exists", DB_NAME], check=True)


if __name__ == "__main__":
    main()
