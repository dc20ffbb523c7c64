"""Does the lease statement's time tell that a honeypot is coming? (issue 15, timing side channel)

An annotator who could tell from next-pair's response time that the pair is a honeypot would watch
those and click through the rest; one who could tell it from the answer's time would know afterwards. This runs the windowed lease statement (annotation.labeling.sql)
on annotate_load's database (20,000 work pairs) with honeypots added, for one annotator, alternately
with a honeypot due and not due (the lease before given back each time). It
prints the median and quartiles of each, and how well the best single threshold on the time tells
them apart (50% is chance): the attacker's best one-shot rule, with no network noise in the way.
Then the same over HTTP, as an annotator sees it: gunicorn with the production configuration (sync
workers) on 127.0.0.1, a second annotator's next-pair, their answer to it (a production pair's
first vote, or a honeypot's, scored against its gold pair), and the next-pair sent right after the
answer (does work left after the response delay the next request?).

    .venv/bin/python bench/lease_timing.py [--runs 300] [--honeypots 800]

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
    parser.add_argument("--honeypots", type=int, default=800, help="each due run, in-process or over HTTP, uses one")
    args = parser.parse_args()
    import annotate_load

    project_id, creds = annotate_load.setup_database(20000, 2)
    from django.db import connection, transaction

    from annotation.labeling.sql import LEASE_SQL
    from annotation.models import Membership, Pair, Project, Segment, Slot
    from qualification.models import GoldPair, Honeypot, HoneypotAnswer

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
    # Each honeypot repeats a gold pair of the honeypot pool, as qualification.honeypots makes them,
    # so that an answer to it is scored and the annotator's standing checked. The pause threshold is
    # out of reach: the answers are whatever "left" is, and the annotators must keep working.
    golds = Pair.objects.bulk_create(
        [Pair(project_id=project_id, segment_a_id=p.segment_a_id, segment_b_id=p.segment_b_id, kind="gold",
              required_votes=0) for p in honeypots]
    )  # fmt: skip
    gold_rows = GoldPair.objects.bulk_create(
        [GoldPair(pair=g, correct="a", explanation="bench", use="honeypot") for g in golds]
    )
    Honeypot.objects.bulk_create([Honeypot(pair=p, gold=g) for p, g in zip(honeypots, gold_rows, strict=True)])
    Project.objects.filter(pk=project_id).update(honeypot_min_count=30000)
    with connection.cursor() as cur:
        cur.execute("ANALYZE")
    membership, http_membership = Membership.objects.filter(project_id=project_id).order_by("user_id")
    # As the app runs it (annotation.labeling.leasing): the soft-commit statement in a transaction
    # of its own, committed. Not rolled back: psycopg forgets every prepared statement of a
    # connection at a rollback, and the statement would be planned afresh (about 3 ms here) each run.
    window_sql, _ = LEASE_SQL[True]
    user_id = membership.user_id
    times = {True: [], False: []}
    kinds = {True: set(), False: set()}
    for k in range(2 * args.runs + 20):
        due = k % 2 == 0
        _give_back(user_id, membership.pk, due)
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
        if k >= 20:  # the first runs prepare the statement (psycopg, then PostgreSQL's generic plan)
            times[due].append(dt * 1000)
    print(f"lease statement, {args.runs} runs each way, {args.honeypots} open honeypots, 20,000 work pairs")
    for due in (False, True):
        q = statistics.quantiles(times[due], n=4)
        print(f"  {'due    ' if due else 'not due'}  median {q[1]:.3f} ms  quartiles {q[0]:.3f}-{q[2]:.3f} ms  "
              f"served: {', '.join(sorted(kinds[due]))}")  # fmt: skip
    print(
        f"best single threshold tells them apart {best_threshold_accuracy(times[True], times[False]):.1%} (chance 50%)"
    )
    scored_before = HoneypotAnswer.objects.count()
    http = over_http(args, project_id, creds[1], http_membership)
    scored = HoneypotAnswer.objects.count() - scored_before
    print(f"\nover HTTP (gunicorn, deploy/gunicorn.conf.py: {GUNICORN_WORKERS} sync workers), {args.runs} runs each way; "
          f"{scored} honeypot answers scored")  # fmt: skip
    for what, label in (("next", "next-pair"), ("answer", "the answer to it"), ("after", "next-pair right after")):
        for due in (False, True):
            q = statistics.quantiles(http[what][due], n=4)
            print(f"  {label:22s} {'honeypot  ' if due else 'production'}  median {q[1]:.3f} ms  "
                  f"quartiles {q[0]:.3f}-{q[2]:.3f} ms")  # fmt: skip
        acc = best_threshold_accuracy(http[what][True], http[what][False])
        print(f"  {'':22s} best single threshold tells them apart {acc:.1%} (chance 50%)")
    connection.close()
    import subprocess

    subprocess.run(["dropdb", "-h", "127.0.0.1", "-U", "postgres", "--if-exists", DB_NAME], check=True)


GUNICORN_WORKERS = 3


def _give_back(user_id: int, membership_id: int, due: bool) -> None:
    """Give back the annotator's lease (its slot free) so that the lease cap never refuses, and set whether a honeypot is due."""
    from annotation.models import Assignment, Membership, Slot

    Slot.objects.filter(holder__annotator_id=user_id).update(holder=None, lease_expires_at=None)
    Assignment.objects.filter(annotator_id=user_id, state="live").update(state="expired")
    Membership.objects.filter(pk=membership_id).update(honeypot_due_in=0 if due else 5)


def over_http(args, project_id: int, cred: tuple[str, str], membership) -> dict:
    """next-pair, the answer and the next next-pair over HTTP, alternately with a honeypot due and not; times in ms."""
    import json
    import signal
    import subprocess
    import urllib.request

    import annotate_load

    port = annotate_load.PORT
    env = {**os.environ, "DEBUG": "0", "LOG_LEVEL": "WARNING", "CELERY_BROKER_URL": "redis://127.0.0.1:6379/14"}
    server = subprocess.Popen(
        [sys.executable, "-m", "gunicorn", "config.wsgi", "-c", str(ROOT / "deploy/gunicorn.conf.py"),
         "--bind", f"127.0.0.1:{port}", "--workers", str(GUNICORN_WORKERS), "--access-logfile", "/dev/null"],
        cwd=ROOT, env=env, start_new_session=True,
    )  # fmt: skip
    # The default queue's worker, on the same cores as in a one-box deployment (it scores honeypot answers).
    subprocess.run([sys.executable, "-m", "celery", "-A", "config", "purge", "-f", "-Q", "default"], cwd=ROOT, env=env,
                   check=False, capture_output=True)  # fmt: skip
    worker = subprocess.Popen(
        [sys.executable, "-m", "celery", "-A", "config", "worker", "-Q", "default", "-c", "1", "--loglevel", "WARNING"],
        cwd=ROOT, env=env, start_new_session=True,
    )  # fmt: skip
    session, csrf = cred
    headers = {
        "Cookie": f"sessionid={session}; csrftoken={csrf}", "X-CSRFToken": csrf,
        "Content-Type": "application/json", "Accept": "application/json", "Host": f"127.0.0.1:{port}",
    }  # fmt: skip
    out = {w: {True: [], False: []} for w in ("next", "answer", "after")}
    try:
        for _ in range(100):
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{port}/accounts/login/", timeout=1)
                break
            except OSError:
                time.sleep(0.2)
        conn = annotate_load.KeepAliveConnection("127.0.0.1", port, headers)

        def post(path: str, body: dict | None = None) -> tuple[int, dict, float]:
            t0 = time.perf_counter()
            status, data = conn.post(path, json.dumps(body).encode() if body else b"")
            dt = (time.perf_counter() - t0) * 1000
            return status, (json.loads(data) if data else {}), dt

        for k in range(2 * args.runs + 30):
            due = k % 2 == 0
            _give_back(membership.user_id, membership.pk, due)
            status, lease, next_ms = post(f"/api/v1/projects/{project_id}/next-pair")
            assert status == 200, (status, lease)
            body = {
                "assignment": lease["assignment"],
                "choice": "left",
                "client_id": str(uuid.uuid4()),
                "decision_ms": 2000,
            }
            status, answer, answer_ms = post("/api/v1/judgements", body)
            assert status == 201, (status, answer)
            status, _, after_ms = post(f"/api/v1/projects/{project_id}/next-pair")  # at once, as label.js prefetches
            assert status == 200, status
            if k >= 30:  # every worker has prepared its statements by now
                out["next"][due].append(next_ms)
                out["answer"][due].append(answer_ms)
                out["after"][due].append(after_ms)
        conn.close()
        time.sleep(5)  # the last answers' scoring (within CLIPWISE_HONEYPOT_SCORE_DELAY_S)
    finally:
        for proc in (server, worker):
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(timeout=30)
    return out


if __name__ == "__main__":
    main()
