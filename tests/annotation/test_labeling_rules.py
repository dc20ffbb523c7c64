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


@pytest.mark.parametrize("first", [False, True], ids=["gap", "first-gap"])
def test_the_sql_honeypot_gap_is_the_python_one(first):
    rates = [1.0, 0.9, 0.5, 0.25, 0.2, 0.15, 0.1, 0.05, 0.01, 1e-3, 1e-9]
    draws = [0.0, 1e-12, 0.05, 0.1, 1 / 3, 0.5, 0.7, 0.95, 0.999999, 1 - 2**-53]
    with connection.cursor() as cur:
        for rate in rates:
            for u in draws:
                cur.execute(
                    f"SELECT {sql.honeypot_gap_sql(u='%(u)s', rate='pr.rate', first=first)} FROM (SELECT %(rate)s AS rate) pr",
                    {"u": u, "rate": rate},
                )
                (gap,) = cur.fetchone()
                assert gap == rules.honeypot_gap(rate=rate, u=u, first=first), (rate, u)


def test_honeypot_gaps_average_one_in_rate_and_the_first_comes_early():
    us = [(k + 0.5) / 10_000 for k in range(10_000)]  # evenly spread draws: the mean of the distribution
    for rate in (0.5, 0.2, 0.1, 0.05):
        gaps = [rules.honeypot_gap(rate=rate, u=u) for u in us]
        assert min(gaps) == 0 and max(gaps) <= 2 / rate - 2
        assert abs(1 / (1 + sum(gaps) / len(gaps)) - rate) < 0.01 * rate + 0.002  # one pair in 1/rate
        assert max(rules.honeypot_gap(rate=rate, u=u, first=True) for u in us) < rules.FIRST_HONEYPOT_WITHIN
    assert rules.honeypot_gap(rate=1.0, u=0.99) == 0
    assert rules.honeypot_gap(rate=0.0, u=0.5) is None
    assert rules.honeypot_due_in_after(due_in=3, rate=0.2, honeypot=False, u=0.5) == 2
    assert rules.honeypot_due_in_after(due_in=3, rate=0.2, honeypot=True, u=0.5) == 4
    assert rules.honeypot_due_in_after(due_in=0, rate=0.2, honeypot=False, u=0.0) == 0  # due, none free: start over
    assert rules.honeypot_due_in_after(due_in=None, rate=0.0, honeypot=False, u=0.5) is None
