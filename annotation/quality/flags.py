"""Rules that flag an annotator for the PM's review (too fast, one side, can't tell, low agreement)."""

from dataclasses import dataclass

import numpy as np
from django.db.models import Count

from annotation.models import Judgement, Project

# Flag thresholds (each needs enough answers to mean something).
FLAG_MIN_ANSWERS = 20
FLAG_TOO_FAST_SHARE = 0.2
FLAG_SIDE_SHARE = 0.15  # |left share - 0.5| above this ...
FLAG_SIDE_Z = 3.0  # ... and this many standard deviations from a fair coin
FLAG_CANT_TELL_RATE = 0.25
FLAG_EQUAL_RATE = 0.5
FLAG_AGREEMENT = 0.6
FLAG_ALPHA_GAIN = 0.02
FLAG_MIN_OVERLAP_ANSWERS = 10


def flagged_counts(*, project: Project) -> dict[int, int]:
    """Judgements flagged for review, per annotator id (a partial index keeps this small)."""
    rows = (
        Judgement.objects.filter(flagged=True, pair__project=project)
        .values("annotator_id")
        .annotate(n=Count("id"))
        .values_list("annotator_id", "n")
    )
    return dict(rows)


@dataclass(frozen=True)
class Flag:
    """Something about an annotator a PM should look at."""

    code: str
    label: str
    detail: str


def annotator_flags(
    *,
    figures: dict,
    project_alpha: float | None,
    honeypot_answered: int,
    honeypot_correct: int,
    project: Project,
    flagged: int,
) -> list[Flag]:
    """The flags an annotator's figures raise, with a sentence each saying what was seen."""
    flags = []
    n = figures.get("judgements", 0)
    timed = figures.get("timed", 0)
    if timed >= FLAG_MIN_ANSWERS and figures.get("too_fast", 0) / timed > FLAG_TOO_FAST_SHARE:
        flags.append(
            Flag(
                "fast",
                "too fast",
                f"{figures['too_fast'] / timed:.0%} of answers came before the clips had played once.",
            )
        )
    sided = figures.get("a", 0) + figures.get("b", 0)
    if sided >= FLAG_MIN_ANSWERS:
        left = figures.get("left", 0) / sided
        z = abs(figures.get("left", 0) - sided / 2) / np.sqrt(sided / 4)
        if abs(left - 0.5) > FLAG_SIDE_SHARE and z >= FLAG_SIDE_Z:
            side, share = ("left", left) if left > 0.5 else ("right", 1 - left)
            flags.append(Flag("side", f"{side} bias", f"Picks the {side} screen in {share:.0%} of left/right answers."))
    if n >= FLAG_MIN_ANSWERS and figures.get("cant_tell", 0) / n > FLAG_CANT_TELL_RATE:
        flags.append(
            Flag("cant_tell", "many can't tell", f"Answers can't tell {figures['cant_tell'] / n:.0%} of the time.")
        )
    if n >= FLAG_MIN_ANSWERS and figures.get("equal", 0) / n > FLAG_EQUAL_RATE:
        flags.append(Flag("equal", "many equal", f"Answers about equal {figures['equal'] / n:.0%} of the time."))
    compared = figures.get("compared", 0)
    if compared >= FLAG_MIN_ANSWERS and figures.get("agreed", 0) / compared < FLAG_AGREEMENT:
        flags.append(
            Flag(
                "agreement",
                "low agreement",
                f"Agrees with the others' majority on {figures['agreed'] / compared:.0%} of pairs.",
            )
        )
    without = figures.get("alpha_without")
    if (project_alpha is not None and without is not None and figures.get("overlap_answers", 0) >= FLAG_MIN_OVERLAP_ANSWERS
            and without - project_alpha > FLAG_ALPHA_GAIN):  # fmt: skip
        flags.append(
            Flag(
                "alpha", "lowers alpha", f"Without their answers alpha rises from {project_alpha:.2f} to {without:.2f}."
            )
        )
    if (
        honeypot_answered >= project.honeypot_min_count
        and honeypot_correct / honeypot_answered < project.honeypot_min_accuracy
    ):
        flags.append(
            Flag("honeypot", "honeypots", f"{honeypot_correct} of {honeypot_answered} honeypots right "
                 f"(minimum {project.honeypot_min_accuracy:.0%}).")
        )  # fmt: skip
    if flagged:
        flags.append(Flag("review", f"{flagged} to review", f"{flagged} judgements are flagged for review."))
    return flags
