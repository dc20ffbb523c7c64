"""Run on the demo's settings (SQLite file): annotator threads label through the real services at once.

Prints one JSON line: votes stored, errors seen. Used by tests/test_demo.py.
"""

import json
import sys
import threading
import uuid
from pathlib import Path

import django
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
django.setup()

from django.core.management import call_command  # noqa: E402
from django.db import connection, connections  # noqa: E402

from annotation.labeling.judging import judgement_submit  # noqa: E402
from annotation.labeling.leasing import pair_next_for  # noqa: E402
from annotation.labeling.pairs import pairs_sample  # noqa: E402
from annotation.models import Judgement  # noqa: E402

from factories import make_project, make_qualified, make_ready_segments, make_user  # noqa: E402

THREADS, VOTES_EACH = int(sys.argv[1]), int(sys.argv[2])

call_command("migrate", interactive=False, verbosity=0)
journal = connection.cursor().execute("PRAGMA journal_mode").fetchone()[0]
project = make_project(name="load", votes_per_pair=3, max_votes_per_pair=3, overlap_fraction=0, honeypot_rate=0)
make_ready_segments(project, 8)
pairs_sample(project=project, n=24, rng=np.random.default_rng(0))
annotators = [make_user(f"load{i}") for i in range(THREADS)]
for user in annotators:
    make_qualified(user, project)
connections.close_all()

errors: list[str] = []
start = threading.Barrier(THREADS)


def label(user) -> None:
    try:
        start.wait()
        for _ in range(VOTES_EACH):
            lease = pair_next_for(annotator=user, project=project.pk)
            if lease is None:
                break
            judgement_submit(
                annotator=user, assignment_token=lease.token, choice="left", client_id=uuid.uuid4(), decision_ms=900
            )
    except Exception as exc:  # noqa: BLE001 - every error is what the test reports
        errors.append(f"{type(exc).__name__}: {exc}")
    finally:
        connections.close_all()


threads = [threading.Thread(target=label, args=(user,)) for user in annotators]
for thread in threads:
    thread.start()
for thread in threads:
    thread.join()
print(json.dumps({"journal_mode": journal, "votes": Judgement.objects.count(), "errors": errors}))
