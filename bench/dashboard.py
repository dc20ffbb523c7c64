"""Benchmark of the PM dashboard on a project with 100,000 judgements from 200 annotators.

Builds the project in its own database with COPY (pairs, slots, leases, judgements,
preferences, honeypots and their scores), then times:

- Krippendorff's alpha on the overlap set: the point value, the bootstrap interval and the
  whole overlap figure (per day, per block, per annotator);
- the full quality computation (what the quality-queue task stores as the QualitySnapshot):
  one read of the answers, then each figure on its arrays, then the whole refresh,
  for a majority-vote project and once with Dawid-Skene preferences rewritten;
- the dashboard page through the Django test client: cold (no snapshot), then p50/p95 over
  repeated requests with a current snapshot, and with an out-of-date one (a new vote since);
  plus the queries per request.

    .venv/bin/python bench/dashboard.py [--judgements 100000] [--annotators 200] [--requests 40] [--keep-db]
    .venv/bin/python bench/dashboard.py --reuse-db     # time again on the database --keep-db left

It creates (and at the end drops) the database clipwise_bench_dashboard on 127.0.0.1:5432.
Only 127.0.0.1 is contacted. Results: bench/RESULTS.md, section "dashboard".
"""

import argparse
import os
import subprocess
import sys
import time
import uuid
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
DB_NAME = "clipwise_bench_dashboard"


def pct(values: list[float], q: float) -> float:
    """The q-quantile (0..1) of values in seconds, in milliseconds."""
    values = sorted(values)
    return values[min(len(values) - 1, int(q * len(values)))] * 1000


def copy_rows(cur, table: str, columns: tuple[str, ...], rows) -> int:
    """COPY rows into table; returns how many."""
    n = 0
    with cur.copy(f"COPY {table} ({', '.join(columns)}) FROM STDIN") as copy:
        for row in rows:
            copy.write_row(row)
            n += 1
    return n


def build(*, n_judgements: int, n_annotators: int, seed: int = 0) -> tuple[int, int]:
    """Fresh database with one project of n_judgements from n_annotators; returns (project id, PM user id)."""
    subprocess.run(["dropdb", "-h", "127.0.0.1", "-U", "postgres", "--if-exists", DB_NAME], check=True)
    subprocess.run(["createdb", "-h", "127.0.0.1", "-U", "postgres", DB_NAME], check=True)
    import django

    django.setup()
    from django.contrib.auth import get_user_model
    from django.core.management import call_command
    from django.db import connection

    from annotation.access.roles import PROJECT_MANAGER
    from annotation.models import Clip, Membership, Pair, Project, Segment, Trajectory
    from qualification.models import GoldPair, QualificationAttempt

    call_command("migrate", verbosity=0)
    rng = np.random.default_rng(seed)
    project = Project.objects.create(
        name="Dashboard bench", environment="HalfCheetah-v5", overlap_fraction=0.15, overlap_votes=5, votes_per_pair=3,
        honeypot_rate=0.05, price_per_comparison="0.0500", alpha_target=0.7,
    )  # fmt: skip
    traj = Trajectory.objects.create(
        project=project,
        source="upload",
        data="bench/none.npz",
        sha256="0" * 64,
        length=30 * 3000,
        obs_dim=17,
        act_dim=6,
    )
    segs = Segment.objects.bulk_create(
        [Segment(trajectory=traj, project=project, start=30 * i, length=30) for i in range(3000)]
    )
    statuses = ["ready"] * 2950 + ["failed"] * 12 + ["pending"] * 38
    Clip.objects.bulk_create(
        [
            Clip(segment=s, status=st, video=f"clips/{i}.mp4" if st == "ready" else "", poster=f"clips/{i}.jpg" if st == "ready" else "",
                 frames=f"clips/{i}.npy" if st == "ready" else "", error="EGL context lost" if st == "failed" else "",
                 fps=30, duration_s=1.5, n_frames=45, width=256, height=256)
            for i, (s, st) in enumerate(zip(segs, statuses, strict=True))
        ],
        batch_size=1000,
    )  # fmt: skip
    seg_ids = np.array([s.pk for s in segs[:2950]])
    User = get_user_model()
    pm = User.objects.create_user(username="bench-pm", password=None, is_staff=True)
    from django.contrib.auth.models import Group

    pm.groups.add(Group.objects.get_or_create(name=PROJECT_MANAGER)[0])
    Membership.objects.create(project=project, user=pm, role=Membership.Role.PM)  # tenancy: the PM is on it
    users = User.objects.bulk_create([User(username=f"annotator{i:03d}", password="!") for i in range(n_annotators)])
    now = datetime.now(UTC).replace(microsecond=0)
    start = now - timedelta(days=14)
    Membership.objects.bulk_create([Membership(project=project, user=u, qualified_at=start) for u in users])
    QualificationAttempt.objects.bulk_create(
        [QualificationAttempt(project=project, annotator=u, number=1, total=20, submitted_at=start, correct_count=20,
                              accuracy=1.0, passed=True) for u in users]
        + [QualificationAttempt(project=project, annotator=u, number=2, total=20, submitted_at=start, correct_count=15,
                                accuracy=0.75, passed=False) for u in users[:30]]
    )  # fmt: skip

    # Who the annotators are: most good, some mediocre, a few random, fast, left-leaning or unsure.
    user_ids = np.array([u.pk for u in users])
    accuracy = rng.uniform(0.85, 0.97, size=n_annotators)
    accuracy[: n_annotators // 10] = rng.uniform(0.6, 0.75, size=n_annotators // 10)
    accuracy[-5:] = np.nan  # random
    left_bias = np.zeros(n_annotators)
    left_bias[n_annotators // 10 : n_annotators // 10 + 5] = 0.3
    cant_tell = np.full(n_annotators, 0.02)
    cant_tell[20:25] = 0.2
    speed = rng.lognormal(np.log(3500), 0.25, size=n_annotators)
    speed[25:30] = 900
    activity = rng.lognormal(0, 0.5, size=n_annotators)

    # Gold pairs, then the work pairs in serving order: overlap 15% (5 votes), honeypots 5% of all (3 votes).
    gold_segs = rng.choice(seg_ids, size=(40, 2), replace=False)
    gold_pairs = Pair.objects.bulk_create(
        [
            Pair(project=project, segment_a_id=int(a), segment_b_id=int(b), kind="gold", required_votes=0)
            for a, b in gold_segs
        ]
    )
    golds = GoldPair.objects.bulk_create(
        [GoldPair(pair=p, correct="a" if i % 2 else "b", explanation="clear") for i, p in enumerate(gold_pairs)]
    )
    mean_votes = 0.95 * (0.15 * 5 + 0.85 * 3) + 0.05 * 3
    n_pairs = int(n_judgements / mean_votes * 1.02) + 10  # a few pairs stay open
    kinds = rng.choice(["overlap", "production", "honeypot"], size=n_pairs, p=[0.95 * 0.15, 0.95 * 0.85, 0.05])
    required = np.where(kinds == "overlap", 5, 3)
    a = rng.integers(0, len(seg_ids), size=2 * n_pairs)
    b = rng.integers(0, len(seg_ids) - 1, size=2 * n_pairs)
    b += b >= a  # distinct segments
    _, first = np.unique(a * len(seg_ids) + b, return_index=True)  # distinct pairs, in draw order
    keep = np.sort(first)[:n_pairs]
    ab = np.stack([seg_ids[a[keep]], seg_ids[b[keep]]], axis=1)
    gold_of = rng.integers(0, len(golds), size=n_pairs)
    honey = kinds == "honeypot"
    ab[honey] = gold_segs[gold_of[honey]]
    truth = rng.choice(np.array(["a", "b", "equal"]), size=n_pairs, p=[0.45, 0.45, 0.10])
    truth[honey] = np.array([golds[g].correct for g in gold_of[honey]])
    cum = np.cumsum(required)
    votes = np.clip(n_judgements - (cum - required), 0, required)  # fill pairs in order until n_judgements
    first_pair_id = gold_pairs[-1].pk + 1
    pair_ids = np.arange(first_pair_id, first_pair_id + n_pairs)

    # Who answers each pair: distinct annotators drawn by activity (Gumbel top-k).
    # In chunks of pairs, so a million pairs by 5,000 annotators never needs all the keys at once.
    chosen = np.empty((n_pairs, 5), dtype=np.int64)
    chunk = max(1, 20_000_000 // n_annotators)
    for lo in range(0, n_pairs, chunk):
        keys = np.log(rng.random((min(chunk, n_pairs - lo), n_annotators))) / activity
        top = np.argpartition(-keys, 5, axis=1)[:, :5]
        order = np.argsort(-np.take_along_axis(keys, top, axis=1), axis=1)
        chosen[lo : lo + len(keys)] = np.take_along_axis(top, order, axis=1)
    rows_pair = np.repeat(np.arange(n_pairs), votes)
    rows_slot = np.concatenate([np.arange(v) for v in votes])
    rows_w = chosen[rows_pair, rows_slot]
    n = len(rows_pair)
    assert n == n_judgements, n
    created = [
        start + timedelta(seconds=float(s)) for s in np.sort(np.arange(n) / n * 14 * 24 * 3600 + rng.uniform(0, 30, n))
    ]
    left_is_a = rng.random(n) < 0.5
    t = truth[rows_pair]
    acc = accuracy[rows_w]
    right = rng.random(n) < np.nan_to_num(acc, nan=0.0)
    wrong_pick = rng.integers(0, 2, size=n)
    others = {"a": ("b", "equal"), "b": ("a", "equal"), "equal": ("a", "b")}
    answer = np.array(
        [tt if ok else others[tt][k] for tt, ok, k in zip(t, right, wrong_pick, strict=True)], dtype=object
    )
    rand = np.isnan(acc)
    answer[rand] = rng.choice(np.array(["a", "b", "equal"]), size=int(rand.sum()))
    lefty = rng.random(n) < left_bias[rows_w]
    answer[lefty] = np.where(left_is_a[lefty], "a", "b")
    unsure = rng.random(n) < cant_tell[rows_w]
    answer[unsure] = "cant_tell"
    decision = np.round(rng.lognormal(np.log(speed[rows_w]), 0.35)).astype(int)

    with connection.cursor() as dj:
        cur = dj.cursor
        complete = votes == required
        last_time = {}
        for i, p in enumerate(rows_pair):
            last_time[p] = created[i]
        copy_rows(
            cur, "annotation_pair",
            ("id", "project_id", "segment_a_id", "segment_b_id", "kind", "required_votes", "votes", "priority", "state",
             "created_at", "completed_at"),
            ((int(pair_ids[i]), project.pk, int(ab[i, 0]), int(ab[i, 1]), str(kinds[i]), int(required[i]), int(votes[i]), 0.0,
              "complete" if complete[i] else "open", start, last_time.get(i) if complete[i] else None) for i in range(n_pairs)),
        )  # fmt: skip
        slot_id = {}
        slot_rows = []
        sid = 1
        for i in range(n_pairs):
            for k in range(int(required[i])):
                slot_id[(i, k)] = sid
                slot_rows.append((sid, int(pair_ids[i]), k, None, None, k < votes[i]))
                sid += 1
        copy_rows(
            cur, "annotation_slot", ("id", "pair_id", "number", "holder_id", "lease_expires_at", "filled"), slot_rows
        )
        copy_rows(
            cur, "annotation_assignment",
            ("id", "pair_id", "annotator_id", "token", "left_is_a", "state", "leased_at", "expires_at"),
            ((i + 1, int(pair_ids[rows_pair[i]]), int(user_ids[rows_w[i]]), uuid.uuid4(), bool(left_is_a[i]), "submitted",
              created[i] - timedelta(seconds=5), created[i] + timedelta(minutes=5)) for i in range(n)),
        )  # fmt: skip
        copy_rows(
            cur, "annotation_judgement",
            ("id", "pair_id", "slot_id", "annotator_id", "assignment_id", "choice", "left_is_a", "decision_ms", "client_id",
             "late", "flagged", "created_at"),
            ((i + 1, int(pair_ids[rows_pair[i]]), slot_id[(int(rows_pair[i]), int(rows_slot[i]))], int(user_ids[rows_w[i]]),
              i + 1, str(answer[i]), bool(left_is_a[i]), int(decision[i]), uuid.uuid4(), False, False, created[i])
             for i in range(n)),
        )  # fmt: skip
        # Majority-vote preferences of the complete work pairs, as pair_aggregate would store them.
        counts = np.zeros((n_pairs, 4), dtype=int)
        code = {"a": 0, "b": 1, "equal": 2, "cant_tell": 3}
        np.add.at(counts, (rows_pair, np.array([code[a] for a in answer])), 1)
        pref_rows = []
        for i in np.flatnonzero(complete & ~honey):
            c = counts[i]
            top = c.max()
            winners = np.flatnonzero(c == top)
            outcome = "split" if len(winners) > 1 else ("a", "b", "equal", "incomparable")[winners[0]]
            mu = {"a": 1.0, "b": 0.0, "equal": 0.5}.get(outcome)
            pref_rows.append((int(pair_ids[i]), outcome, mu, *map(int, c), top / c.sum(), "majority", last_time[i]))
        copy_rows(
            cur, "annotation_preference",
            ("pair_id", "outcome", "mu_a", "votes_a", "votes_b", "votes_equal", "votes_cant_tell", "agreement", "method",
             "created_at"),
            pref_rows,
        )  # fmt: skip
        honey_idx = np.flatnonzero(honey)
        honeypot_id = {int(i): k + 1 for k, i in enumerate(honey_idx)}
        copy_rows(cur, "qualification_honeypot", ("id", "pair_id", "gold_id"),
                  ((honeypot_id[int(i)], int(pair_ids[i]), golds[gold_of[i]].pk) for i in honey_idx))  # fmt: skip
        copy_rows(
            cur, "qualification_honeypotanswer",
            ("judgement_id", "honeypot_id", "project_id", "annotator_id", "correct", "created_at"),
            ((j + 1, honeypot_id[int(rows_pair[j])], project.pk, int(user_ids[rows_w[j]]), bool(answer[j] == truth[rows_pair[j]]),
              created[j]) for j in np.flatnonzero(honey[rows_pair])),
        )  # fmt: skip
        for table in ("annotation_pair", "annotation_slot", "annotation_assignment", "annotation_judgement",
                      "annotation_preference", "qualification_honeypot", "qualification_honeypotanswer"):  # fmt: skip
            cur.execute(f"SELECT setval(pg_get_serial_sequence('{table}', 'id'), (SELECT max(id) FROM {table}))")
        cur.execute("ANALYZE")
    return project.pk, pm.pk


def timed(fn, repeat: int = 1) -> tuple[float, object]:
    """Best wall time of fn() over repeat runs, in ms, and its last result."""
    best, result = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t0)
    return best * 1000, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--judgements", type=int, default=100_000)
    parser.add_argument("--annotators", type=int, default=200)
    parser.add_argument("--requests", type=int, default=40)
    parser.add_argument("--keep-db", action="store_true")
    parser.add_argument("--reuse-db", action="store_true", help="time on the database a --keep-db run left")
    args = parser.parse_args()
    os.environ.update(
        {
            "DJANGO_SETTINGS_MODULE": "config.settings.dev",
            "DATABASE_URL": f"postgres://postgres@127.0.0.1:5432/{DB_NAME}",
            "DB_CONN_MAX_AGE": "600",
            "DEBUG": "0",
            "ALLOWED_HOSTS": "testserver,127.0.0.1",
            "CELERY_BROKER_URL": os.environ.get("BENCH_BROKER_URL", "redis://127.0.0.1:6379/12"),
            "LOG_LEVEL": "WARNING",
        }
    )
    if args.reuse_db:
        import django

        django.setup()
        from django.contrib.auth import get_user_model

        from annotation.labeling.aggregation import preferences_apply_majority
        from annotation.models import Project

        project = Project.objects.get(name="Dashboard bench")
        project_id, pm_id = project.pk, get_user_model().objects.get(username="bench-pm").pk
        if project.aggregation_method != "majority":  # a run stopped during its Dawid-Skene part
            project.aggregation_method = "majority"
            project.save(update_fields=["aggregation_method"])
            preferences_apply_majority(project=project)
        print(f"Reusing {DB_NAME}", flush=True)
    else:
        print(f"Building {args.judgements:,} judgements from {args.annotators} annotators in {DB_NAME} ...", flush=True)
        t0 = time.perf_counter()
        project_id, pm_id = build(n_judgements=args.judgements, n_annotators=args.annotators)
        print(f"  built in {time.perf_counter() - t0:.1f} s", flush=True)
    # What the build dirtied is written out and vacuumed before anything is timed, as autovacuum and
    # the checkpointer would have done long before on a live site.
    import psycopg

    with psycopg.connect(f"postgresql://postgres@127.0.0.1:5432/{DB_NAME}", autocommit=True) as pg:
        pg.execute("VACUUM (ANALYZE)")
        pg.execute("CHECKPOINT")

    from django.contrib.auth import get_user_model
    from django.db import connection
    from django.test import Client
    from django.test.utils import CaptureQueriesContext

    from annotation import crowd
    from annotation.models import Judgement, Pair, Project, QualitySnapshot
    from annotation.quality.answers import work_answers
    from annotation.quality.figures import (
        annotator_activity,
        choice_distribution,
        crowd_comparison,
        overlap_agreement,
        throughput,
    )
    from annotation.quality.snapshot import quality_snapshot_refresh

    project = Project.objects.get(pk=project_id)
    with connection.cursor() as cur:
        cur.execute(
            "SELECT count(*), count(DISTINCT j.annotator_id), count(*) FILTER (WHERE p.kind = 'overlap'), "
            "count(DISTINCT j.pair_id) FILTER (WHERE p.kind = 'overlap') FROM annotation_judgement j "
            "JOIN annotation_pair p ON p.id = j.pair_id WHERE p.project_id = %s",
            [project_id],
        )
        n_j, n_a, n_overlap, n_units = cur.fetchone()
    print(f"  {n_j:,} judgements, {n_a} annotators, {Pair.objects.filter(project=project).count():,} pairs; "
          f"overlap set: {n_units:,} pairs, {n_overlap:,} answers")  # fmt: skip

    print("\nAgreement (Krippendorff's alpha, nominal, overlap set only)")
    rows = list(
        Judgement.objects.filter(
            pair__project=project, pair__kind="overlap", choice__in=["a", "b", "equal"]
        ).values_list("pair_id", "choice")
    )
    _, units = np.unique([r[0] for r in rows], return_inverse=True)
    counts = crowd.value_counts(
        units=units, labels=np.array([{"a": 0, "b": 1, "equal": 2}[r[1]] for r in rows]), n_units=units.max() + 1
    )
    ms, value = timed(lambda: crowd.alpha_nominal(counts), repeat=5)
    print(f"  alpha point value            {ms:8.1f} ms   alpha = {value:.4f}")
    ms, ci = timed(lambda: crowd.alpha_bootstrap(counts, rng=np.random.default_rng(2017), n_resamples=1000))
    print(f"  bootstrap, 1000 resamples    {ms:8.1f} ms   95% interval {ci[0]:.4f}-{ci[1]:.4f}")
    ms, answers = timed(lambda: work_answers(project=project), repeat=2)
    print("\nQuality computation (the quality-queue task, stored as the QualitySnapshot)")
    print(
        f"  read the answers, one pass   {ms:8.1f} ms   ({len(answers):,} answers on {len(answers.pair_ids):,} pairs)"
    )
    ms, figures = timed(lambda: overlap_agreement(answers), repeat=2)
    print(f"  overlap figure               {ms:8.1f} ms   (alpha + bootstrap + per day/block + "
          f"{len(figures['per_annotator'])} leave-one-out)")  # fmt: skip
    for name, fn in (
        ("annotator activity", lambda: annotator_activity(answers)),
        ("throughput", lambda: throughput(answers)),
        ("choices", lambda: choice_distribution(answers)),
        ("Dawid-Skene vs majority", lambda: crowd_comparison(answers)),
    ):
        ms, _ = timed(fn, repeat=2)
        print(f"  {name:<28} {ms:8.1f} ms")
    ms, snapshot = timed(lambda: quality_snapshot_refresh(project=project, force=True), repeat=2)
    print(f"  full refresh                 {ms:8.1f} ms   ({len(str(snapshot.data)) / 1024:.0f} kB of JSON; "
          f"target under 10 s at 2 million judgements)")  # fmt: skip

    client = Client()
    client.force_login(get_user_model().objects.get(pk=pm_id))
    url = f"/projects/{project_id}/dashboard/"

    def get() -> float:
        t = time.perf_counter()
        response = client.get(url)
        assert response.status_code == 200, response.status_code
        return time.perf_counter() - t

    print(f"\nDashboard page {url} (Django test client, DEBUG off, PostgreSQL; {args.requests} requests each)")
    QualitySnapshot.objects.filter(project=project).delete()
    print(f"  cold (no snapshot: queues it)       {get() * 1000:8.1f} ms")
    get()
    times = [get() for _ in range(args.requests)]
    with CaptureQueriesContext(connection) as queries:
        get()
    print(f"  current snapshot   p50 {pct(times, .5):6.1f} ms  p95 {pct(times, .95):6.1f} ms  max {max(times) * 1000:6.1f} ms  "
          f"({len(queries)} queries)")  # fmt: skip
    # One more vote counted: the snapshot is out of date but young, so it is shown and a refresh queued.
    first = Pair.objects.filter(project=project, state="open", kind="production").order_by("id").first()
    Pair.objects.filter(pk=first.pk).update(votes=first.votes + 1)
    stale = [get() for _ in range(args.requests)]
    print(
        f"  out-of-date (1 new vote) p50 {pct(stale, 0.5):6.1f} ms  p95 {pct(stale, 0.95):6.1f} ms  max {max(stale) * 1000:6.1f} ms"
    )
    Pair.objects.filter(pk=first.pk).update(votes=first.votes)

    project.aggregation_method = "dawid_skene"
    project.save(update_fields=["aggregation_method"])
    ms, _ = timed(lambda: quality_snapshot_refresh(project=project, force=True))
    print(f"\nDawid-Skene project, first refresh (every preference rewritten): {ms:.0f} ms")
    ms, _ = timed(lambda: quality_snapshot_refresh(project=project, force=True), repeat=2)
    print(f"Dawid-Skene project, a later refresh (refit, changed outcomes rewritten): {ms:.0f} ms")
    project.aggregation_method = "majority"
    project.save(update_fields=["aggregation_method"])
    quality_snapshot_refresh(project=project, force=True)
    target = 300
    ok = pct(times, 0.95) < target
    print(f"\ntarget p95 < {target} ms with a current snapshot: {'met' if ok else 'NOT MET'}")
    connection.close()
    if not args.keep_db:
        subprocess.run(["dropdb", "-h", "127.0.0.1", "-U", "postgres", "--if-exists", DB_NAME], check=False)


if __name__ == "__main__":
    main()
