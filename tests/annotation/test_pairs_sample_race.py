"""Sampling pairs while another process creates the same pair: the sample skips it instead of failing."""

import threading

import numpy as np
import psycopg
import pytest
from django.db import connection

from annotation.labeling.pairs import pairs_sample
from annotation.models import Pair

from factories import make_project, make_ready_segments


@pytest.mark.django_db(transaction=True)
def test_a_pair_another_process_creates_meanwhile_is_skipped_not_an_error():
    """Seen in the closed loop: active selection created a pair between the sampler's read and its insert."""
    project = make_project(name="Race", overlap_fraction=0.0)
    s0, s1 = make_ready_segments(project, 2)  # the only pair there is: (s0, s1) in either order
    params = connection.get_connection_params()
    other = psycopg.connect(**{k: v for k, v in params.items() if k in ("dbname", "user", "host", "port", "password")})
    try:
        with other.cursor() as cur:  # another process, its transaction still open: the sampler cannot see it
            for a, b in ((s0.pk, s1.pk), (s1.pk, s0.pk)):
                cur.execute(
                    """INSERT INTO annotation_pair (project_id, segment_a_id, segment_b_id, kind, required_votes, votes,
                                                    priority, state, created_at)
                       VALUES (%s, %s, %s, 'production', 3, 0, 0, 'open', now())""",
                    [project.pk, a, b],
                )
        commit = threading.Timer(1.0, other.commit)  # while the sampler's insert waits on the unique index
        commit.start()
        created = pairs_sample(project=project, n=1, rng=np.random.default_rng(0))
        commit.join()
    finally:
        other.close()
    assert created == []
    assert Pair.objects.filter(project=project).count() == 2  # the other process's pairs, nothing half-made
