"""Correcting a vote without rewriting it: a PM voids a judgement, with a reason, and the pair asks for another.

Judgements are append-only (annotation.models.labeling). A void is a second record beside the
judgement (who, why, when). From then on the judgement does not count anywhere: the pair's vote
counter drops by one, the pair is open again with one more slot for a replacement vote, and its
Preference (derived from the votes) is removed until the replacement arrives and the pair is
aggregated again on the votes that count. So a pair never shows more votes than judgements that
count, and exports and training runs made afterwards leave the voided vote out.
"""

from django.db import IntegrityError, transaction
from django.db.models import F, Max

from annotation.core.errors import ClipwiseError, Conflict, NotFound
from annotation.labeling.aggregation import pair_aggregated_send
from annotation.labeling.rules import SERVED_KINDS
from annotation.models import Judgement, JudgementVoid, Pair, Preference, QualitySnapshot, Slot

#: Votes that can be voided: production and overlap pairs. A honeypot answer scores its annotator
#: against a known answer (qualification); it is not a vote on the pair.
VOIDABLE_KINDS = tuple(k for k in SERVED_KINDS if k != Pair.Kind.HONEYPOT)
#: The longest reason kept.
MAX_REASON_CHARS = 2000


def judgement_void(*, judgement_id: int, author, reason: str) -> JudgementVoid:
    """Void a judgement: it stops counting, and its pair is reopened for a replacement vote.

    Two PMs voiding the same judgement at once make one void: the pair row is locked first,
    and the void's one-to-one key refuses a second one in any case.

    Raises:
        ClipwiseError: no reason, or a reason over MAX_REASON_CHARS; a judgement on a honeypot.
        NotFound: no such judgement. Conflict: already voided (code already_voided).
    """
    reason = (reason or "").strip()
    if not reason:
        raise ClipwiseError("reason: say why this vote should no longer count.", field="reason")
    if len(reason) > MAX_REASON_CHARS:
        raise ClipwiseError(f"reason: at most {MAX_REASON_CHARS} characters.", field="reason")
    pair_id = Judgement.with_voided.filter(pk=judgement_id).values_list("pair_id", flat=True).first()
    if pair_id is None:
        raise NotFound(f"There is no judgement {judgement_id}.")
    try:
        with transaction.atomic():
            pair = Pair.objects.select_for_update().get(pk=pair_id)
            if pair.kind not in VOIDABLE_KINDS:
                raise ClipwiseError(
                    "Only votes on production and overlap pairs can be voided; a honeypot answer scores the "
                    "annotator against a known answer.",
                    field="judgement",
                )
            if JudgementVoid.objects.filter(judgement_id=judgement_id).exists():
                raise Conflict("This judgement is voided already.", code="already_voided")
            void = JudgementVoid.objects.create(judgement_id=judgement_id, author=author, reason=reason)
            last = Slot.objects.filter(pair=pair).aggregate(n=Max("number"))["n"]
            Slot.objects.create(pair=pair, number=(-1 if last is None else last) + 1)
            Pair.objects.filter(pk=pair.pk).update(votes=F("votes") - 1, state=Pair.State.OPEN, completed_at=None)
            Preference.objects.filter(pair=pair).delete()
            # The stored figures counted this vote; a count alone would not tell once a replacement arrives.
            QualitySnapshot.objects.filter(project_id=pair.project_id).delete()
            pair_aggregated_send(project_id=pair.project_id)
    except IntegrityError as exc:
        raise Conflict("This judgement is voided already.", code="already_voided") from exc
    return void
