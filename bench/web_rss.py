"""Memory of one gunicorn web worker after its first request, and whether it loaded torch.

Starts gunicorn (config.wsgi, one sync worker) on 127.0.0.1, sends one GET to the login page
and one to the API schema (the first request imports the URL configuration and every view),
then reads the worker's VmRSS from /proc and looks in its memory maps for libtorch.

    .venv/bin/python bench/web_rss.py [--repeat 3] [--settings config.settings.test] [--root CHECKOUT]

Needs PostgreSQL on 127.0.0.1:5432 (the pages read no rows; the database ``postgres`` is used).
Results: bench/RESULTS.md, section "web_rss".
"""

import argparse
import os
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PORT = int(os.environ.get("BENCH_PORT", "18766"))


def _children(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout.split()
    return [int(p) for p in out]


def _rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError(f"no VmRSS for {pid}")


def _loaded_torch(pid: int) -> bool:
    return "libtorch" in Path(f"/proc/{pid}/maps").read_text()


def measure(settings: str, root: Path = ROOT) -> tuple[float, bool]:
    """(RSS in MiB, torch loaded) of a fresh worker after its first requests."""
    env = {
        **os.environ,
        "DJANGO_SETTINGS_MODULE": settings,
        "DATABASE_URL": os.environ.get("DATABASE_URL", "postgres://postgres@127.0.0.1:5432/postgres"),
        "CELERY_BROKER_URL": os.environ.get("CELERY_BROKER_URL", "redis://127.0.0.1:6379/9"),
    }
    server = subprocess.Popen(
        [sys.executable, "-m", "gunicorn", "config.wsgi", "-w", "1", "-b", f"127.0.0.1:{PORT}", "--log-level", "warning"],
        cwd=root, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                for path in ("/accounts/login/", "/api/v1/schema"):
                    try:
                        with urllib.request.urlopen(f"http://127.0.0.1:{PORT}{path}", timeout=30) as resp:
                            resp.read()
                    except urllib.error.HTTPError as exc:  # answered: the schema asks for a sign-in
                        exc.read()
                break
            except OSError:
                if server.poll() is not None or time.monotonic() > deadline:
                    server.terminate()
                    raise RuntimeError(
                        f"gunicorn did not answer: {server.communicate(timeout=30)[1].decode()[-2000:]}"
                    ) from None
                time.sleep(0.3)
        (worker,) = _children(server.pid)
        return _rss_mib(worker), _loaded_torch(worker)
    finally:
        server.terminate()
        server.wait(timeout=30)


def main() -> None:
    """Print the worker's RSS (MiB) and whether it loaded torch, for each repeat."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--settings", default="config.settings.test")
    parser.add_argument(
        "--root", type=Path, default=ROOT, help="the checkout to serve (e.g. a worktree of an older commit)"
    )
    args = parser.parse_args()
    rows = [measure(args.settings, args.root) for _ in range(args.repeat)]
    for i, (rss, torch) in enumerate(rows, 1):
        print(f"run {i}: worker RSS {rss:.1f} MiB after the first requests; torch loaded: {torch}")
    print(f"median RSS {sorted(r for r, _ in rows)[len(rows) // 2]:.1f} MiB")


if __name__ == "__main__":
    main()
