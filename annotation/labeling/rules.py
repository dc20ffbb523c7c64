"""The labeling rules in plain Python (no Django): screen answers, the majority vote, outcomes, codes.

The PostgreSQL statements in annotation.labeling.sql state the same rules in SQL on the hot path;
tests/annotation/test_labeling_rules.py keeps the two equal. The model choices in
annotation.models (Choice, Preference.Outcome, Pair.Kind) carry the same values.
"""

import math
import uuid
from collections import Counter
from collections.abc import Mapping
from datetime import datetime, timedelta

from annotation.core.errors import ClipwiseError, Conflict

#: Answers in segment terms (annotation.models.Choice).
A, B, EQUAL, CANT_TELL = "a", "b", "equal", "cant_tell"
#: The outcomes of a pair besides A, B and EQUAL (annotation.models.Preference.Outcome).
INCOMPARABLE, SPLIT = "incomparable", "split"
OUTCOMES = (A, B, EQUAL, INCOMPARABLE, SPLIT)

#: Kinds of pair that production work serves (gold pairs are for qualification only).
SERVED_KINDS = ("production", "overlap", "honeypot")
#: The served kinds that are work, in the serving order; honeypots come by the annotator's schedule.
WORK_KINDS = ("production", "overlap")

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


#: An answer counts as watched once this share of the clips' duration has passed since they were
#: served: the page waits for a full play-through, and the margin absorbs the page's load time,
#: timer granularity and the clocks of two machines (the lease and the answer are both stamped by
#: the database on the fast path, by the web process on the ORM path).
WATCH_TOLERANCE = 0.9


def answer_too_early(*, served_at: datetime, duration_s: float | None, now: datetime) -> bool:
    """Whether an answer at ``now`` came before both clips (``duration_s`` long) could have played once.

    Measured from ``served_at``: the lease for production work, the item being served for a
    qualification test item. The two clips play side by side, so pass the longer duration. A clip
    without a known duration cannot be timed and never makes an answer too early.
    """
    if not duration_s:
        return False
    return (now - served_at).total_seconds() < WATCH_TOLERANCE * duration_s


def watched_at(*, served_at: datetime, duration_s: float | None) -> datetime:
    """When a pair served at ``served_at`` (clips ``duration_s`` long, the longer one) could have played through once."""
    return served_at + timedelta(seconds=WATCH_TOLERANCE * (duration_s or 0.0))


def watch_from_after(*, now: datetime, live: list[tuple[datetime, float | None]]) -> datetime | None:
    """When a pair leased ``now`` can start playing, if later than now; None: at once.

    ``live`` holds the annotator's other live leases on the project, as (when each could start
    playing, its longer clip's duration). Only one pair plays at a time (the page's pair fetched
    ahead waits for the one on screen), so the new pair's watching time starts once they all could
    have played through: one watching time never buys two answers. sql.WATCH_FROM states the same.
    """
    end = max((watched_at(served_at=start, duration_s=d) for start, d in live), default=now)
    return end if end > now else None


def watching_check(*, served_at: datetime, duration_s: float | None, now: datetime) -> None:
    """Refuse an answer that came before both clips could have played once (answer_too_early), saying why.

    The qualification flow calls it for a test item with the time the item was served.

    Raises:
        Conflict: code ``answered_too_early``.
    """
    if answer_too_early(served_at=served_at, duration_s=duration_s, now=now):
        raise Conflict(
            f"Watch both clips to the end before answering: they are {duration_s:.1f} s long and were shown "
            f"{max(0.0, (now - served_at).total_seconds()):.1f} s ago. Your answer was not saved; answer again "
            "once they have played through.",
            code="answered_too_early",
        )


def answer_too_fast(
    *,
    decision_ms: int | None,
    served_at: datetime,
    answered_at: datetime,
    duration_s: float | None,
    min_decision_ms: int,
) -> bool:
    """Whether a stored answer was too fast: reported quicker than min_decision_ms, or before the clips played once."""
    if decision_ms is not None and decision_ms < min_decision_ms:
        return True
    return answer_too_early(served_at=served_at, duration_s=duration_s, now=answered_at)


def too_fast_pause_due(*, too_fast: list[bool], window: int, share: float) -> bool:
    """Whether an annotator's recent answers (newest first, at most ``window``) are mostly too fast.

    Judged only on a full window (window 0 turns the check off); "mostly" is more than ``share``.
    """
    if window <= 0 or len(too_fast) < window:
        return False
    recent = too_fast[:window]
    return sum(recent) / window > share


#: An annotator's first honeypot comes within this many pairs of their first production pair.
FIRST_HONEYPOT_WITHIN = 10
#: The longest gap drawn (a honeypot rate near 0 would otherwise overflow the counter).
MAX_HONEYPOT_GAP = 1_000_000


def honeypot_gap(*, rate: float, u: float, first: bool = False) -> int | None:
    """Pairs to serve before an annotator's next honeypot, drawn from ``u`` (uniform in [0, 1)); None: never.

    Uniform on 0 .. 2/rate - 2, so one pair in 1/rate is a honeypot on average, no gap is longer
    than 2/rate - 2 and nothing about one gap tells the next. The first gap (``first``: the
    annotator has had none yet) is at most FIRST_HONEYPOT_WITHIN - 1, so checks start at once.
    sql.HONEYPOT_GAP states the same rule; tests/annotation/test_labeling_rules.py keeps them equal.
    """
    if rate <= 0:
        return None
    span = 2 / rate - 1
    if first:
        span = min(span, FIRST_HONEYPOT_WITHIN)
    return int(min(math.floor(u * span), MAX_HONEYPOT_GAP))


def honeypot_due(*, due_in: int | None, rate: float) -> bool:
    """Whether the next pair served should be a honeypot: the annotator's countdown has run out."""
    return rate > 0 and due_in is not None and due_in <= 0


def honeypot_due_in_after(*, due_in: int | None, rate: float, honeypot: bool, u: float) -> int | None:
    """The annotator's countdown after a pair is served (``due_in``: before it, the first gap drawn if none yet).

    A honeypot served, or one that was due (and none was free), starts a new gap; any other pair
    counts down by one.
    """
    if rate <= 0:
        return due_in
    if honeypot or honeypot_due(due_in=due_in, rate=rate):
        return honeypot_gap(rate=rate, u=u)
    return due_in - 1
