"""The speed check: an annotator whose recent answers are mostly too fast is paused and those answers flagged.

"Too fast" is annotation.labeling.rules.answer_too_fast: reported quicker than the project's
``min_decision_ms``, or stored before both clips could have played through once since the lease.
The check runs only after an answer that is itself too fast (the submit statement says so), so
careful annotators pay nothing for it. Synthetic annotators are exempt (their speed is a script's).

Like a honeypot failure, a pause keeps every judgement and flags the too-fast ones for the PM's
review, with the full reason on the membership (the dashboard shows it; the annotator is only told
their work is paused for review). Flagged answers are not counted again, so after a PM lifts the
pause the check starts over from the answers it did not flag.
"""

from django.db import transaction
from django.db.models.functions import Coalesce

from annotation.access.memberships import membership_set_status
from annotation.labeling.rules import answer_too_fast, too_fast_pause_due
from annotation.models import Judgement, Membership, Project


def annotator_speed_check(*, annotator_id: int, project: Project) -> bool:
    """Pause the annotator on the project and flag their too-fast answers if most recent ones were too fast.

    Returns:
        True when this call paused them.
    """
    window = project.too_fast_window
    if window <= 0:
        return False
    rows = list(
        Judgement.objects.filter(annotator_id=annotator_id, pair__project=project, flagged=False)
        .order_by("-pk")
        .values_list(
            "pk",
            "decision_ms",
            "created_at",
            Coalesce("assignment__watch_from", "assignment__leased_at"),
            "pair__segment_a__clip__duration_s",
            "pair__segment_b__clip__duration_s",
        )[:window]
    )
    fast_ids = [
        pk
        for pk, ms, answered_at, served_at, da, db in rows
        if answer_too_fast(
            decision_ms=ms,
            served_at=served_at,
            answered_at=answered_at,
            duration_s=max(da or 0, db or 0),
            min_decision_ms=project.min_decision_ms,
        )
    ]
    fast_set = set(fast_ids)
    if not too_fast_pause_due(
        too_fast=[pk in fast_set for pk, *_ in rows], window=window, share=project.too_fast_share
    ):
        return False
    with transaction.atomic():
        membership = Membership.objects.select_for_update().filter(project=project, user_id=annotator_id).first()
        if membership is None or membership.status != Membership.Status.ACTIVE:
            return False
        flagged = Judgement.objects.filter(pk__in=fast_ids, flagged=False).update(flagged=True)
        membership_set_status(
            membership=membership,
            status=Membership.Status.PAUSED,
            reason=(
                f"Answering too fast: {len(fast_ids)} of the last {window} answers came in under "
                f"{project.min_decision_ms} ms or before the clips had played once (the project allows "
                f"{project.too_fast_share:.0%}); {flagged} judgements are flagged for review."
            ),
        )
    return True
