"""The labeling rules stated once in Python (annotation.labeling.rules) and the SQL hot path agree."""

import itertools

import pytest
from django.db import connection

from annotation.core.errors import ClipwiseError
from annotation.labeling import rules, sql
from annotation.models import Choice, Pair, Preference

pytestmark = pytest.mark.django_db


def _all_counts(most: int):
    for va, vb, ve, vc in itertools.product(range(most + 1), repeat=4):
        if 0 < va + vb + ve + vc <= most:
            yield va, vb, ve, vc


def test_the_sql_plurality_is_the_python_majority_for_every_count_of_up_to_seven_votes():
    counts = list(_all_counts(7))
    values = ", ".join(f"({va}, {vb}, {ve}, {vc})" for va, vb, ve, vc in counts)
    with connection.cursor() as cur:
        cur.execute(f"SELECT va, vb, ve, vc, {sql.PLURALITY} FROM (VALUES {values}) AS v(va, vb, ve, vc)")
        rows = cur.fetchall()
    assert len(rows) == len(counts) == 329
    for va, vb, ve, vc, top, outcome in rows:
        expected, expected_top = rules.majority_outcome(
            {rules.A: va, rules.B: vb, rules.EQUAL: ve, rules.CANT_TELL: vc}
        )
        # The statement leaves a tie at the top to the follow-up (NULL); Python calls it a split.
        assert (outcome or rules.SPLIT, top) == (expected, expected_top), (va, vb, ve, vc)


def test_the_sql_mu_of_each_outcome_is_the_python_mu():
    with connection.cursor() as cur:
        for outcome in rules.OUTCOMES:
            cur.execute(f"SELECT CASE %s {sql.MU_CASE} END", [outcome])
            (mu,) = cur.fetchone()
            assert (None if mu is None else float(mu)) == rules.MU.get(outcome), outcome


def test_the_rules_use_the_models_values():
    assert set(rules.OUTCOMES) == set(Preference.Outcome.values)
    assert {rules.A, rules.B, rules.EQUAL, rules.CANT_TELL} == set(Choice.values)
    assert set(rules.SERVED_KINDS) == set(Pair.Kind.values) - {Pair.Kind.GOLD}


def test_a_screen_answer_maps_to_segment_terms_by_screen_order():
    assert rules.screen_to_segment("left", left_is_a=True) == rules.A
    assert rules.screen_to_segment("left", left_is_a=False) == rules.B
    assert rules.screen_to_segment("right", left_is_a=False) == rules.A
    assert rules.screen_to_segment("equal", left_is_a=False) == rules.EQUAL
    with pytest.raises(ClipwiseError) as err:
        rules.screen_to_segment("up", left_is_a=True)
    assert err.value.field == "choice" and "left, right, equal, cant_tell" in err.value.message
