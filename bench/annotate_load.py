"""Load benchmark of the annotation cycle (lease the next pair, submit a judgement) on gunicorn + PostgreSQL.

Simulated annotators loop next-pair -> (the first KiB of both clips through their checked
per-lease URLs, as a video element asks; --no-media skips it) -> judgement over keep-alive HTTP connections at
1, 5, 20 and 50 at once, each level for a bounded time. Prints cycles/s and p50/p95/p99
per endpoint, the load client's own CPU use, the CPU the server used per cycle (gunicorn's
processes, PostgreSQL's) and how many of the machine's cores were busy, then checks the
invariants in the database. The load client is a minimal HTTP/1.1 keep-alive client
(KeepAliveConnection), because http.client's header parsing took CPU from the server on
these shared cores. The hot tables are VACUUMed before each level (this machine's PostgreSQL has autovacuum off;
--no-vacuum skips it). The server's database connections are renewed every 10 s
(BENCH_CONN_MAX_AGE; the product default is 60 s): the run starts from empty assignment and
judgement tables, and a connection's prepared statements keep the generic plans they got while
those tables were empty (sequential scans) for as long as it lives. Renewing re-plans them as
the tables grow, which a production cluster's autoanalyze and 60 s connections do over minutes
on tables that are not empty to begin with. BENCH_CONN_MAX_AGE=600 shows the stale plans.

    .venv/bin/python bench/annotate_load.py [--seconds 15] [--levels 1,5,20,50] [--workers 3]
        [--worker-class sync|gthread --threads N] [--session-engine ENGINE] [--keep-db]

The simulated annotators answer the moment a pair is leased, so the bench project does not
require watching and has the speed check off (require_watching=False, too_fast_window=0): it
measures the server's cost per cycle, not a person's pace. Each annotator holds one lease at a
time, under the default lease cap of 2.

It creates (and at the end drops) the database clipwise_bench (BENCH_DB names another) on 127.0.0.1:5432.
Only 127.0.0.1 is contacted. Results: bench/RESULTS.md, section "annotate_load".
"""

import argparse
import http.client
import json
import os
import resource
import secrets
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from importlib import import_module
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
DB_NAME = os.environ.get("BENCH_DB", "clipwise_bench")  # another name where several people share the box
PORT = int(os.environ.get("BENCH_PORT", "18765"))
RESULTS_LOCK = threading.Lock()


def pct(values: list[float], q: float) -> float:
    """The q-quantile (0..1) of values, in milliseconds."""
    if not values:
        return float("nan")
    values = sorted(values)
    return values[min(len(values) - 1, int(q * len(values)))] * 1000


def setup_database(n_pairs: int, n_users: int) -> tuple[int, list[tuple[str, str]]]:
    """Fresh database with one project, ready clips, n_pairs pairs and qualified annotators with sessions."""
    subprocess.run(["dropdb", "-h", "127.0.0.1", "-U", "postgres", "--if-exists", DB_NAME], check=True)
    subprocess.run(["createdb", "-h", "127.0.0.1", "-U", "postgres", DB_NAME], check=True)
    import django

    django.setup()
    from django.conf import settings
    from django.contrib.auth import get_user_model
    from django.core.files.base import ContentFile
    from django.core.files.storage import default_storage
    from django.core.management import call_command
    from django.db import transaction
    from django.utils import timezone

    call_command("migrate", verbosity=0)
    import numpy as np

    from annotation.models import Clip, Membership, Pair, Project, Segment, Slot, Trajectory

    # Answers come at once: no watching rule and no speed check (see the module docstring).
    project = Project.objects.create(
        name="Load test", environment="HalfCheetah-v5", require_watching=False, too_fast_window=0
    )
    traj = Trajectory.objects.create(
        project=project, source="upload", data="bench/none.npz", sha256="0" * 64, length=30 * 200, obs_dim=17, act_dim=6
    )
    segs = Segment.objects.bulk_create(
        [Segment(trajectory=traj, project=project, start=30 * i, length=30) for i in range(200)]
    )
    Clip.objects.bulk_create(
        [
            Clip(segment=s, status="ready", video=f"bench-clips/{i}.mp4", poster=f"bench-clips/{i}.jpg", frames=f"bench-clips/{i}.npy",
                 fps=30, duration_s=1.5, n_frames=45, width=256, height=256)
            for i, s in enumerate(segs)
        ]
    )  # fmt: skip
    # Real files behind the clips (64 KiB of noise each), so the media checks send bytes as for a real clip.
    for i in range(200):  # through the storage API: the file system or the object store, as configured
        name = f"bench-clips/{i}.mp4"
        if not default_storage.exists(name) or default_storage.size(name) != 65536:
            default_storage.delete(name)
            default_storage.save(name, ContentFile(os.urandom(65536)))
    rng = np.random.default_rng(0)
    with transaction.atomic():
        pairs = []
        seen = set()
        while len(pairs) < n_pairs:
            i, j = (int(x) for x in rng.choice(200, size=2, replace=False))
            if (i, j) in seen:
                continue
            seen.add((i, j))
            pairs.append(Pair(project=project, segment_a=segs[i], segment_b=segs[j], required_votes=3))
        pairs = Pair.objects.bulk_create(pairs, batch_size=2000)
        Slot.objects.bulk_create([Slot(pair=p, number=k) for p in pairs for k in range(3)], batch_size=5000)
    from django.db import connection

    with connection.cursor() as cur:
        cur.execute("ANALYZE")
    User = get_user_model()
    SessionStore = import_module(settings.SESSION_ENGINE).SessionStore
    creds = []
    for i in range(n_users):
        user = User.objects.create_user(username=f"bench{i}", password=None)
        Membership.objects.create(project=project, user=user, qualified_at=timezone.now())
        store = SessionStore()  # the configured engine's, so the server reads it back
        store["_auth_user_id"] = str(user.pk)
        store["_auth_user_backend"] = next(b for b in settings.AUTHENTICATION_BACKENDS if "axes" not in b)
        store["_auth_user_hash"] = user.get_session_auth_hash()
        store.save()
        creds.append((store.session_key, secrets.token_hex(16)))
    return project.pk, creds


class KeepAliveConnection:
    """A minimal HTTP/1.1 keep-alive client for this bench's two JSON endpoints.

    http.client parses every response's headers with the email package; at a few hundred
    requests a second that is most of the load client's CPU, which it takes from the server on
    these two shared cores. This sends the same requests and reads the status line,
    Content-Length and body (what the loop needs), and opens a new connection when the server
    closes one.
    """

    def __init__(self, host: str, port: int, headers: dict[str, str], timeout: float = 30.0) -> None:
        self.address, self.timeout, self.sock, self.buf = (host, port), timeout, None, b""
        self.head = "".join(f"{k}: {v}\r\n" for k, v in headers.items())

    def _connect(self) -> None:
        self.sock = socket.create_connection(self.address, timeout=self.timeout)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.buf = b""

    def post(self, path: str, body: bytes) -> tuple[int, bytes]:
        """POST body to path; returns (status, response body)."""
        request = f"POST {path} HTTP/1.1\r\n{self.head}Content-Length: {len(body)}\r\n\r\n".encode() + body
        return self._send(request)

    def get_range(self, path: str, first: int, last: int) -> tuple[int, bytes]:
        """GET bytes first..last of path (what a video element asks for first); returns (status, body)."""
        return self._send(f"GET {path} HTTP/1.1\r\n{self.head}Range: bytes={first}-{last}\r\n\r\n".encode())

    def _send(self, request: bytes) -> tuple[int, bytes]:
        for attempt in (0, 1):
            if self.sock is None:
                self._connect()
            try:
                self.sock.sendall(request)
                return self._response()
            except (ConnectionError, OSError):
                self.close()  # the server closed an idle connection: one retry on a new one
                if attempt:
                    raise
        raise AssertionError("unreachable")

    def _response(self) -> tuple[int, bytes]:
        buf = self.buf
        while (end := buf.find(b"\r\n\r\n")) < 0:
            chunk = self.sock.recv(65536)
            if not chunk:
                raise ConnectionError("the server closed the connection")
            buf += chunk
        head = buf[:end].lower()
        status = int(head[9:12])
        start = head.find(b"\r\ncontent-length:")
        length = int(head[start + 17 : head.find(b"\r\n", start + 2)]) if start >= 0 else 0
        if start < 0 and status not in (204, 304):
            raise ValueError(f"response without Content-Length: {head[:200]!r}")
        total = end + 4 + length
        while len(buf) < total:
            chunk = self.sock.recv(65536)
            if not chunk:
                raise ConnectionError("the server closed the connection mid-response")
            buf += chunk
        self.buf = buf[total:]
        if b"\r\nconnection: close" in head:
            self.close()
        return status, buf[end + 4 : total]

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
        self.sock, self.buf = None, b""


class Annotator(threading.Thread):
    """One simulated annotator: next-pair, then judgement, over one keep-alive connection."""

    def __init__(self, project_id: int, session: str, csrf: str, stop_at: float, results: dict, media: bool) -> None:
        super().__init__(daemon=True)
        self.project_id, self.stop_at, self.results, self.media = project_id, stop_at, results, media
        self.headers = {
            "Cookie": f"sessionid={session}; csrftoken={csrf}",
            "X-CSRFToken": csrf,
            "Content-Type": "application/json",
            "Accept": "application/json",
            "Host": f"127.0.0.1:{PORT}",
        }

    def _post(self, conn, path: str, body: bytes) -> tuple[int, bytes, float]:
        t0 = time.perf_counter()
        status, data = conn.post(path, body)
        return status, data, time.perf_counter() - t0

    def run(self) -> None:
        conn = KeepAliveConnection("127.0.0.1", PORT, self.headers)
        nxt, sub, media, errors = [], [], [], 0
        cycles = 0
        while time.perf_counter() < self.stop_at:
            status, data, dt = self._post(conn, f"/api/v1/projects/{self.project_id}/next-pair", b"")
            nxt.append(dt)
            if status == 204:
                break
            if status != 200:
                errors += 1
                continue
            lease = json.loads(data)
            if self.media:
                for side in ("left", "right"):
                    t0 = time.perf_counter()
                    got, _ = conn.get_range(lease[side]["video"], 0, 1023)
                    media.append(time.perf_counter() - t0)
                    errors += got != 206
            body = json.dumps(
                {
                    "assignment": lease["assignment"],
                    "choice": "left",
                    "client_id": str(uuid.uuid4()),
                    "decision_ms": 800,
                }
            ).encode()
            status, _, dt = self._post(conn, "/api/v1/judgements", body)
            sub.append(dt)
            if status == 201:
                cycles += 1
            else:
                errors += 1
        conn.close()
        with RESULTS_LOCK:
            self.results["next"].extend(nxt)
            self.results["submit"].extend(sub)
            self.results["media"].extend(media)
            self.results["cycles"] += cycles
            self.results["errors"] += errors


def server_cpu_seconds(server_pgid: int) -> tuple[float, float]:
    """CPU seconds used so far by (the gunicorn processes, all PostgreSQL processes), from /proc.

    A process's own time plus its reaped children's: backends that exit (connections are
    renewed) and recycled workers are counted in their parent, the postmaster or gunicorn's master.
    """
    tick = os.sysconf("SC_CLK_TCK")
    web = db = 0.0
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            with open(f"/proc/{entry.name}/stat") as f:
                stat = f.read()
        except OSError:
            continue
        comm = stat[stat.index("(") + 1 : stat.rindex(")")]
        fields = stat[stat.rindex(")") + 2 :].split()
        used = sum(int(x) for x in fields[11:15]) / tick  # utime, stime, cutime, cstime
        if comm.startswith("postgres"):
            db += used
        elif int(fields[2]) == server_pgid:  # the process group gunicorn was started in
            web += used
    return web, db


def machine_busy_seconds() -> float:
    """CPU seconds all cores have spent busy (not idle or waiting on I/O) since boot, from /proc/stat."""
    with open("/proc/stat") as f:
        fields = [int(x) for x in f.readline().split()[1:]]
    return (sum(fields[:8]) - fields[3] - fields[4]) / os.sysconf("SC_CLK_TCK")


def run_level(
    project_id: int, creds, n: int, seconds: float, server_pgid: int | None = None, *, media: bool = True
) -> dict:
    """n annotators for `seconds`; returns throughput, latencies and the CPU used per cycle."""
    results = {"next": [], "submit": [], "media": [], "cycles": 0, "errors": 0}
    cpu0 = resource.getrusage(resource.RUSAGE_SELF)
    srv0 = server_cpu_seconds(server_pgid) if server_pgid else (0.0, 0.0)
    busy0 = machine_busy_seconds()
    t0 = time.perf_counter()
    threads = [Annotator(project_id, s, c, t0 + seconds, results, media) for s, c in creds[:n]]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    cpu1 = resource.getrusage(resource.RUSAGE_SELF)
    srv1 = server_cpu_seconds(server_pgid) if server_pgid else (0.0, 0.0)
    busy = (machine_busy_seconds() - busy0) / wall
    client_cpu = (cpu1.ru_utime - cpu0.ru_utime + cpu1.ru_stime - cpu0.ru_stime) / wall
    per_cycle = 1000 / max(1, results["cycles"])  # ms of CPU per completed cycle
    return {"n": n, "wall": wall, "cycles_per_s": results["cycles"] / wall, "errors": results["errors"],
            "client_cores": client_cpu, "web_ms": (srv1[0] - srv0[0]) * per_cycle,
            "db_ms": (srv1[1] - srv0[1]) * per_cycle, "busy_cores": busy, **{k: results[k] for k in ("next", "submit", "media")}}  # fmt: skip


def vacuum() -> None:
    """VACUUM ANALYZE the hot tables, standing in for autovacuum between levels.

    A production PostgreSQL vacuums continually; this machine's cluster runs with
    autovacuum off, so without this each level would inherit the dead row versions of the
    levels before it (every vote updates a slot twice, its pair and its assignment).
    """
    from django.db import connection

    with connection.cursor() as cur:
        # annotation_membership: every lease counts down its annotator's honeypot schedule there.
        for table in (
            "annotation_slot",
            "annotation_pair",
            "annotation_assignment",
            "annotation_judgement",
            "annotation_membership",
        ):
            cur.execute(f"VACUUM (ANALYZE) {table}")
        # Write out what setup and the levels before dirtied, so that the checkpointer's CPU (counted
        # with PostgreSQL's) belongs to the level that dirtied the pages: without it the same code
        # measured 2.8 and 6.1 ms of database CPU a cycle in two runs of one sitting.
        cur.execute("CHECKPOINT")


def check_invariants() -> list[str]:
    """The invariants the load must not break; returns the broken ones."""
    from django.db import connection

    checks = {
        "pair over its required votes": "SELECT count(*) FROM annotation_pair WHERE votes > required_votes",
        "votes disagree with judgements": "SELECT count(*) FROM annotation_pair p WHERE votes <> (SELECT count(*) FROM annotation_judgement j WHERE j.pair_id = p.id)",
        "annotator twice on a pair": "SELECT count(*) FROM (SELECT 1 FROM annotation_judgement GROUP BY pair_id, annotator_id HAVING count(*) > 1) t",
        "slot with two judgements": "SELECT count(*) FROM (SELECT 1 FROM annotation_judgement GROUP BY slot_id HAVING count(*) > 1) t",
        "filled slot still held": "SELECT count(*) FROM annotation_slot WHERE filled AND holder_id IS NOT NULL",
        "open pair with all its votes": "SELECT count(*) FROM annotation_pair WHERE state = 'open' AND votes >= required_votes",
        "complete pair without a preference": "SELECT count(*) FROM annotation_pair p WHERE state = 'complete' AND NOT EXISTS (SELECT 1 FROM annotation_preference f WHERE f.pair_id = p.id)",
        "preference counts disagree with judgements": """SELECT count(*) FROM annotation_preference f WHERE (f.votes_a, f.votes_b, f.votes_equal, f.votes_cant_tell) <> (
            SELECT count(*) FILTER (WHERE j.choice = 'a'), count(*) FILTER (WHERE j.choice = 'b'),
                   count(*) FILTER (WHERE j.choice = 'equal'), count(*) FILTER (WHERE j.choice = 'cant_tell')
            FROM annotation_judgement j WHERE j.pair_id = f.pair_id)""",
    }
    broken = []
    with connection.cursor() as cur:
        for name, sql in checks.items():
            cur.execute(sql)
            n = cur.fetchone()[0]
            if n:
                broken.append(f"{name}: {n}")
    return broken


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=15.0)
    parser.add_argument("--levels", default="1,5,20,50")
    parser.add_argument("--workers", type=int, default=3, help="gunicorn workers")
    parser.add_argument("--worker-class", default="sync", help="gunicorn worker class (sync, gthread)")
    parser.add_argument("--threads", type=int, default=1, help="threads per gthread worker")
    parser.add_argument("--pairs", type=int, default=20000)
    parser.add_argument("--keep-db", action="store_true")
    parser.add_argument(
        "--no-vacuum",
        action="store_true",
        help="do not VACUUM between levels (this machine's PostgreSQL runs with autovacuum off)",
    )
    parser.add_argument(
        "--no-media",
        dest="media",
        action="store_false",
        help="do not fetch the two clips' first KiB through their checked URLs after each lease",
    )
    parser.add_argument("--session-engine", default=None, help="SESSION_ENGINE for the server (default: the settings')")
    args = parser.parse_args()
    levels = [int(x) for x in args.levels.split(",")]
    env = {
        **os.environ,
        "DJANGO_SETTINGS_MODULE": "config.settings.dev",
        "DATABASE_URL": f"postgres://postgres@127.0.0.1:5432/{DB_NAME}",
        "DB_CONN_MAX_AGE": os.environ.get("BENCH_CONN_MAX_AGE", "10"),  # see the module docstring
        "DEBUG": "0",
        "LOG_LEVEL": "WARNING",
        "CELERY_BROKER_URL": "redis://127.0.0.1:6379/14",
    }
    if args.session_engine:
        env["SESSION_ENGINE"] = args.session_engine
    os.environ.update(env)
    print(f"Setting up {args.pairs} pairs and {max(levels)} annotators ...", flush=True)
    project_id, creds = setup_database(args.pairs, max(levels))
    server = subprocess.Popen(
        [sys.executable, "-m", "gunicorn", "config.wsgi", "-c", str(ROOT / "deploy/gunicorn.conf.py"),
         "--bind", f"127.0.0.1:{PORT}", "--workers", str(args.workers), "--worker-class", args.worker_class, "--threads", str(args.threads),
         "--access-logfile", "/dev/null"],
        cwd=ROOT, env=env, start_new_session=True,
    )  # fmt: skip
    try:
        for _ in range(100):
            try:
                http.client.HTTPConnection("127.0.0.1", PORT, timeout=1).request("GET", "/accounts/login/")
                break
            except OSError:
                time.sleep(0.2)
        run_level(project_id, creds, 2, 2.0, media=args.media)  # warm up every worker's connections
        print(
            f"\ngunicorn {args.worker_class} x{args.workers}{f' ({args.threads} threads)' if args.worker_class == 'gthread' else ''}, PostgreSQL, {args.seconds:.0f} s per level, keep-alive HTTP/1.1 client threads"
        )
        print(
            f"{'annotators':>10} {'cycles/s':>9} {'next p50/p95/p99 ms':>22} {'submit p50/p95/p99 ms':>24} {'media p50/p95/p99 ms':>23} {'errors':>7} {'client cores':>13} {'CPU ms/cycle web+db':>20} {'busy cores':>10}"
        )
        for n in levels:
            if not args.no_vacuum:
                vacuum()
            r = run_level(project_id, creds, n, args.seconds, server.pid, media=args.media)
            fmt = lambda xs: f"{pct(xs, 0.5):5.1f}/{pct(xs, 0.95):5.1f}/{pct(xs, 0.99):6.1f}"  # noqa: E731
            print(
                f"{n:>10} {r['cycles_per_s']:>9.1f} {fmt(r['next']):>22} {fmt(r['submit']):>24} {fmt(r['media']) if r['media'] else '-':>23} {r['errors']:>7} {r['client_cores']:>13.2f} {r['web_ms']:>11.2f} + {r['db_ms']:4.2f} {r['busy_cores']:>10.2f}",
                flush=True,
            )
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=30)
    broken = check_invariants()
    print("\ninvariants:", "all hold" if not broken else "BROKEN: " + "; ".join(broken))
    from django.db import connection

    connection.close()
    if not args.keep_db:
        subprocess.run(["dropdb", "-h", "127.0.0.1", "-U", "postgres", "--if-exists", DB_NAME], check=False)
    if broken:
        sys.exit(1)


if __name__ == "__main__":
    main()
