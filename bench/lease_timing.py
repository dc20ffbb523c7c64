"""Does the lease statement's time tell that a honeypot is coming? (issue 15, timing side channel)

An annotator who could tell from next-pair's response time that the pair is a honeypot would watch
those and click through the rest; one who could tell it from the answer's time would know afterwards. This runs the windowed lease statement (annotation.labeling.sql)
on annotate_load's database (20,000 work pairs) with honeypots added, for one annotator, alternately
with a honeypot due and not due (the lease before given back each time). It
prints the median and quartiles of each, and how well the best single threshold on the time tells
them apart (50% is chance): the attacker's best one-shot rule, with no network noise in the way.
Then the same for the answer to each leased pair (judgement_submit, as the API calls it).

    .venv/bin/python bench/lease_timing.py [--runs 300] [--honeypots 400]

Uses the database clipwise_bench (BENCH_DB names another) on 127.0.0.1:5432, dropped at the end.
Results: bench/RESULTS.md, section "lease_timing".
"""

import argparse
import os
import statistics
import sys
import time
import uuid
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))
DB_NAME = os.environ.get("BENCH_DB", "clipwise_bench")
os.environ.setdefault("DJANGO_SETTINGS_MODULE", "config.settings.dev")
os.environ["DATABASE_URL"] = f"postgres://postgres@127.0.0.1:5432/{DB_NAME}"


def best_threshold_accuracy(due: list[float], not_due: list[float]) -> float:
    """The accuracy of the best rule 'due if time > t' (or '< t') over both samples, 0.5 being chance."""
    labelled = sorted([(t, 1) for t in due] + [(t, 0) for t in not_due])
    n_due, n = len(due), len(labelled)
    best, due_below = 0.5, 0
    for i, (_, is_due) in enumerate(labelled, start=1):
        due_below += is_due
        # 'due if above': the not-due ones below are right, and the due ones above.
        right = (i - due_below) + (n_due - due_below)
        best = max(best, right / n, (n - right) / n)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=300, help="runs each way (each due run uses up one honeypot)")
    parser.add_argument("--honeypots", type=int, default=400)
    args = parser.parse_args()
    import annotate_load

    project_id, _ = annotate_load.setup_database(20000, 1)
    from django.db import connection, transaction

    from annotation.labeling.judging import judgement_submit
    from annotation.labeling.sql import LEASE_SQL
    from annotation.models import Assignment, Membership, Pair, Project, Segment, Slot

    Project.objects.filter(pk=project_id).update(honeypot_rate=0.1)
    segs = list(Segment.objects.filter(project_id=project_id).order_by("id"))
    honeypots = Pair.objects.bulk_create(
        [
            Pair(project_id=project_id, segment_a=segs[i % len(segs)],
                 segment_b=segs[(i + 1 + i // len(segs)) % len(segs)], kind="honeypot",
                 required_votes=1000)
            for i in range(args.honeypots)
        ]
    )  # fmt: skip
    Slot.objects.bulk_create([Slot(pair=p, number=k) for p in honeypots for k in range(3)])
    with connection.cursor() as cur:
        cur.execute("ANALYZE")
    membership = Membership.objects.get(project_id=project_id)
    # As the app runs it (annotation.labeling.leasing): the soft-commit statement in a transaction
    # of its own, committed. Not rolled back: psycopg forgets every prepared statement of a
    # connection at a rollback, and the statement would be planned afresh (about 3 ms here) each run.
    window_sql, _ = LEASE_SQL[True]
    user_id = membership.user_id
    times = {True: [], False: []}
    submits = {True: [], False: []}
    user = membership.user
    kinds = {True: set(), False: set()}
    for k in range(2 * args.runs + 20):
        due = k % 2 == 0
        # The lease before: given back (its slot free), so that the lease cap never refuses.
        Slot.objects.filter(holder__annotator_id=user_id).update(holder=None, lease_expires_at=None)
        Assignment.objects.filter(annotator_id=user_id, state="live").update(state="expired")
        Membership.objects.filter(pk=membership.pk).update(honeypot_due_in=0 if due else 5)
        params = {
            "project": project_id, "kinds": ["production", "overlap"], "user": user_id,
            "token": uuid.uuid4(), "left_is_a": True, "first_u": 0.5, "gap_u": 0.5,
        }  # fmt: skip
        with transaction.atomic(), connection.connection.cursor() as cur:  # psycopg's own: no Django wrapper timed
            t0 = time.perf_counter()
            cur.execute(window_sql, params)
            row = cur.fetchone()
            dt = time.perf_counter() - t0
        kinds[due].add(Pair.objects.get(pk=row[2]).kind)
        # The answer, through the service as the API calls it (the vote statement, then any follow-up).
        t0 = time.perf_counter()
        judgement_submit(
            annotator=user, assignment_token=row[1], choice="left", client_id=uuid.uuid4(), decision_ms=2000
        )
        submit_dt = time.perf_counter() - t0
        if k >= 20:  # the first runs prepare the statement (psycopg, then PostgreSQL's generic plan)
            times[due].append(dt * 1000)
            submits[due].append(submit_dt * 1000)
    print(f"lease statement, {args.runs} runs each way, {args.honeypots} open honeypots, 20,000 work pairs")
    for due in (False, True):
        q = statistics.quantiles(times[due], n=4)
        print(f"  {'due    ' if due else 'not due'}  median {q[1]:.3f} ms  quartiles {q[0]:.3f}-{q[2]:.3f} ms  "
              f"served: {', '.join(sorted(kinds[due]))}")  # fmt: skip
    print(
        f"best single threshold tells them apart {best_threshold_accuracy(times[True], times[False]):.1%} (chance 50%)"
    )
    print("the answer to it (judgement_submit: a production pair's first vote, or a honeypot's)")
    for due in (False, True):
        q = statistics.quantiles(submits[due], n=4)
        print(f"  {'honeypot  ' if due else 'production'}  median {q[1]:.3f} ms  quartiles {q[0]:.3f}-{q[2]:.3f} ms")
    print(
        f"best single threshold tells them apart {best_threshold_accuracy(submits[True], submits[False]):.1%} (chance 50%)"
    )
    connection.close()
    import subprocess

    subprocess.run(["dropdb", "-h", "127.0.0.1", "-U", "postgres", "--if-exists", DB_NAME], check=True)


if __name__ == "__main__":
    main()
