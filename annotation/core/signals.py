"""Signals: how lower layers tell higher ones (and other apps) that something happened, without importing them."""

from django.dispatch import Signal

#: Sent right after a judgement on a honeypot pair is stored, before the pair is aggregated: on
#: the ORM path inside the submitting transaction, on the PostgreSQL fast path in the vote's
#: follow-up transaction (the vote itself has committed by then; the beat sweep
#: honeypot_answers_backfill scores an answer whose follow-up died). Keyword arguments:
#: judgement_id, pair_id, annotator_id, project_id (ints). A receiver's writes commit or roll
#: back with that transaction. qualification scores the answer against its gold pair here
#: (qualification.honeypots).
honeypot_judged = Signal()

#: Sent after the transaction that aggregated a pair of a project commits (a Preference was
#: stored or changed). Keyword argument: project_id (int). annotation.quality.snapshot queues a
#: refresh of the project's quality figures here (connected in annotation.apps); a receiver
#: must not raise, the votes are stored.
pair_aggregated = Signal()
