"""The labeling rules in plain Python (no Django): screen answers, the majority vote, outcomes, codes.

The PostgreSQL statements in annotation.labeling.sql state the same rules in SQL on the hot path;
tests/annotation/test_labeling_rules.py keeps the two equal. The model choices in
annotation.models (Choice, Preference.Outcome, Pair.Kind) carry the same values.
"""

import uuid
from collections import Counter
from collections.abc import Mapping

from annotation.core.errors import ClipwiseError

#: Answers in segment terms (annotation.models.Choice).
A, B, EQUAL, CANT_TELL = "a", "b", "equal", "cant_tell"
#: The outcomes of a pair besides A, B and EQUAL (annotation.models.Preference.Outcome).
INCOMPARABLE, SPLIT = "incomparable", "split"
OUTCOMES = (A, B, EQUAL, INCOMPARABLE, SPLIT)

#: Kinds of pair that production work serves (gold pairs are for qualification only).
SERVED_KINDS = ("production", "overlap", "honeypot")

#: Screen answers (what the annotator pressed) -> segment terms, by screen order.
SCREEN_CHOICES = ("left", "right", "equal", "cant_tell")

#: mu_a, the probability mass on A, of each outcome that trains a model.
MU = {A: 1.0, B: 0.0, EQUAL: 0.5}

#: Choice codes of annotation.crowd (can't tell is a missing value there).
CODE = {A: 0, B: 1, EQUAL: 2}
OUTCOME_OF_CODE = {code: outcome for outcome, code in CODE.items()}


def screen_to_segment(choice: str, *, left_is_a: bool) -> str:
    """Map a screen answer to segment terms (A better, B better, equal, can't tell)."""
    if choice == "left":
        return A if left_is_a else B
    if choice == "right":
        return B if left_is_a else A
    if choice in (EQUAL, CANT_TELL):
        return choice
    raise ClipwiseError(
        f"choice must be one of {', '.join(SCREEN_CHOICES)}, not {choice!r}.", field="choice", code="bad_choice"
    )


def parse_uuid(value, *, field: str) -> uuid.UUID:
    """A UUID from a request field, or a ClipwiseError that names the field."""
    if isinstance(value, uuid.UUID):
        return value
    try:
        return uuid.UUID(str(value))
    except ValueError:
        raise ClipwiseError(f"{field} must be a UUID, not {str(value)[:40]!r}.", field=field, code="bad_id") from None


def majority(choices: list[str]) -> tuple[str | None, int]:
    """The strict plurality choice and its count, or (None, top count) on a tie at the top."""
    counts = Counter(choices).most_common()
    if not counts:
        return None, 0
    if len(counts) > 1 and counts[0][1] == counts[1][1]:
        return None, counts[0][1]
    return counts[0]


def outcome_for(winner: str | None) -> str:
    """The pair's outcome from the majority winner: no winner is a split, a can't-tell majority incomparable."""
    if winner is None:
        return SPLIT
    if winner == CANT_TELL:
        return INCOMPARABLE
    return winner


def majority_outcome(counts: Mapping[str, int]) -> tuple[str, int]:
    """The outcome of vote counts by choice, and the top count (the rule the SQL hot path states too)."""
    winner, top = majority(list(Counter(counts).elements()))
    return outcome_for(winner), top
