"""Signals annotation sends for the apps built on it (annotation itself imports none of them)."""

from django.dispatch import Signal

#: Sent by judgement_submit inside the submitting transaction, right after a judgement on a
#: honeypot pair is stored and before the pair is aggregated. Keyword arguments:
#: judgement_id, pair_id, annotator_id, project_id (ints). A receiver's writes commit or roll
#: back with the judgement; an exception in a receiver fails the submit. qualification scores
#: the answer against its gold pair here (qualification.honeypots).
honeypot_judged = Signal()
