"""The PostgreSQL statements of the hot path (lease, submit, aggregate), and nothing else.

Each states in SQL a rule that annotation.labeling.rules states in Python; the tests in
tests/annotation/test_aggregation.py and test_labeling_rules.py keep them equal.
"""

from django.contrib.auth import get_user_model

from annotation.access.roles import SYNTHETIC_ANNOTATOR
from annotation.labeling.rules import FIRST_HONEYPOT_WITHIN, MAX_HONEYPOT_GAP, MU, WATCH_TOLERANCE, WORK_KINDS

#: The judgement `{j}` counts: no PM voided it (annotation.labeling.voiding). Every SQL read of votes has it.
COUNTED = "NOT EXISTS (SELECT 1 FROM annotation_judgementvoid jv WHERE jv.judgement_id = {j}.id)"

#: rules.MU as the branches of a SQL CASE on an outcome.
MU_CASE = " ".join(f"WHEN '{outcome}' THEN {mu:.1f}" for outcome, mu in MU.items())

#: Pick the best free slot, lock it (PostgreSQL re-checks its conditions under the lock),
#: expire the lease it replaces, insert the new lease, take the slot, and return the media:
#: one round trip. The uncorrelated membership test runs once; when it fails nothing is
#: returned and the caller finds out why on the slow path.
#: The slot conditions: not filled, and not held by a lease that is still running.
FREE_SLOT = "NOT s.filled AND (s.holder_id IS NULL OR s.lease_expires_at < now())"

#: The annotator may do production work on the project now: an active account, an active,
#: qualified membership, and the project handing out work. Checked inside the lease and
#: submit statements, so a pause or a removal takes effect on the very next request.
MAY_WORK = f"""
    SELECT 1 FROM annotation_membership m
    JOIN {get_user_model()._meta.db_table} u ON u.id = m.user_id
    JOIN annotation_project pr ON pr.id = m.project_id
    WHERE m.project_id = {{project}} AND m.user_id = %(user)s AND m.status = 'active' AND m.qualified_at IS NOT NULL
      AND u.is_active AND pr.status = 'active'
"""

#: The annotator's live leases on the project: handed out, not answered, released or run out
#: (the ORM path counts the same in leasing._live_leases).
LIVE_LEASES = """
    SELECT count(*) FROM annotation_assignment l JOIN annotation_pair lp ON lp.id = l.pair_id
    WHERE l.annotator_id = %(user)s AND l.state = 'live' AND l.expires_at >= now() AND lp.project_id = %(project)s
"""

#: Another lease is allowed: fewer live leases than the project's max_live_leases. The count is
#: exact because the caller holds the annotator's lease lock (leasing._lease_lock), taken before
#: this statement and so before its snapshot: two racing requests of one annotator take turns.
UNDER_LEASE_CAP = (
    f"""({LIVE_LEASES}) < (SELECT cap.max_live_leases FROM annotation_project cap WHERE cap.id = %(project)s)"""
)

#: The pairs an annotator may be given (when SCHEDULE's may_lease holds). Pairs are tested once
#: each (not once per slot): never shown to this annotator, a free slot, both clips ready.
#: "Never shown" is a probe of the pair's few assignments for each candidate, whatever the
#: statistics say: OFFSET 0 keeps it a per-candidate subquery and "+ 0" keeps it off the
#: annotator index. With statistics that still counted an empty assignment table (a new
#: deployment before autoanalyze, or this box with autovacuum off), PostgreSQL instead held the
#: annotator's whole history in memory and compared every candidate with all of it
#: (docs/adr/0003-lease-probes-each-candidate.md).
CANDIDATE_CHECKS = f"""
      AND NOT EXISTS (SELECT 1 FROM annotation_assignment a WHERE a.pair_id = p.id AND a.annotator_id + 0 = %(user)s OFFSET 0)
      AND EXISTS (SELECT 1 FROM annotation_slot s WHERE s.pair_id = p.id AND {FREE_SLOT})
      AND EXISTS (SELECT 1 FROM annotation_clip c WHERE c.segment_id = p.segment_a_id AND c.status = 'ready')
      AND EXISTS (SELECT 1 FROM annotation_clip c WHERE c.segment_id = p.segment_b_id AND c.status = 'ready')
"""

#: Work pairs (production and overlap, %(kinds)s) in serving order, along pair_serving_idx.
SERVING_ORDER = "ORDER BY p.priority DESC, p.kind_rank, p.remaining, p.id"
#: The same order backwards: pair_serving_idx walked from its end.
TAIL_ORDER = "ORDER BY p.priority, p.kind_rank DESC, p.remaining DESC, p.id DESC"
PAIR_COLUMNS = "p.id, p.priority, p.kind_rank, p.remaining, p.segment_a_id, p.segment_b_id"
OPEN_WORK = "p.project_id = %(project)s AND p.state = 'open' AND p.kind = ANY(%(kinds)s)"
#: The open work pairs as pair_open_work_idx's condition says it (a literal list, so the planner
#: can use the partial index; WORK_KINDS).
OPEN_WORK_LITERAL = (
    "p.project_id = %(project)s AND p.state = 'open' AND p.kind IN ("
    + ", ".join(f"'{kind}'" for kind in WORK_KINDS)
    + ")"
)


def walked_sql(rows: str, *, walk: int, window: int) -> str:
    """Branch 1 (work): at most `window` candidates among the first `walk` pairs that `rows` lists.

    The walk, not the candidates, is bounded: an annotator who has seen every pair it passes costs
    `walk` probes, whatever the project's size (issue 18: the first 300,000 pairs of the serving
    order all seen would be 300,000 probes, about 0.4 s, on every lease).
    """
    return f"""
    SELECT p.id, p.priority, p.kind_rank, p.remaining, 1 AS branch
    FROM ({rows} LIMIT {int(walk)}) p
    WHERE (SELECT sched.may_lease FROM sched)
    {CANDIDATE_CHECKS}
    LIMIT {int(window)}"""


#: The open work pairs from the best, and from the last (a heavy annotator has walked the serving
#: order: what is left for them is at its end).
SERVING_ROWS = f"SELECT {PAIR_COLUMNS} FROM annotation_pair p WHERE {OPEN_WORK} {SERVING_ORDER}"
TAIL_ROWS = f"SELECT {PAIR_COLUMNS} FROM annotation_pair p WHERE {OPEN_WORK} {TAIL_ORDER}"
#: The open work pairs in id order from a random one (the start CTE), wrapping round to the
#: first: for an annotator who has seen most pairs everywhere in the order, a random stretch.
#: An index-only scan of pair_open_work_idx, which carries the columns read here: reading whole
#: rows in id order, PostgreSQL preferred the primary key and filtered out complete pairs as it
#: went (6 rows read a pair found at a million pairs), a walk as long as the complete pairs in
#: the stretch.
SAMPLE_ROWS = (
    f"(SELECT {PAIR_COLUMNS} FROM annotation_pair p WHERE {OPEN_WORK_LITERAL} AND p.id >= (SELECT id FROM start) "
    "ORDER BY p.id LIMIT {walk}) UNION ALL "
    f"(SELECT {PAIR_COLUMNS} FROM annotation_pair p WHERE {OPEN_WORK_LITERAL} AND p.id < (SELECT id FROM start) "
    "ORDER BY p.id LIMIT {walk})"
)
#: Where the random stretch starts: an id drawn uniformly (%(sample_u)s) between the first and the
#: last open work pair's (two probes of pair_open_work_idx).
START = f"""SELECT min(p.id) + floor(%(sample_u)s * (max(p.id) - min(p.id) + 1))::bigint AS id
    FROM annotation_pair p WHERE {OPEN_WORK_LITERAL}"""


def honeypot_gap_sql(*, u: str, rate: str, first: bool) -> str:
    """rules.honeypot_gap in SQL: the gap drawn from the uniform draw `u` at the rate `rate` (SQL expressions, rate > 0)."""
    span = f"least(2 / {rate} - 1, {FIRST_HONEYPOT_WITHIN})" if first else f"(2 / {rate} - 1)"
    return f"least(floor({u} * {span}), {MAX_HONEYPOT_GAP})::int"


#: What the lease needs to know about the annotator, once: whether they may have another lease
#: (they may work here and are under the lease cap; the uncorrelated tests run once), and their
#: honeypot schedule: the countdown (the first gap drawn from %(first_u)s when they have none yet)
#: from which a honeypot is due (rules.honeypot_due). One probe of membership_unique; no row
#: (so no candidates) when they are not a member.
SCHEDULE = f"""
    SELECT m.id AS membership_id, pr.honeypot_rate AS rate,
           EXISTS ({MAY_WORK.format(project="%(project)s")}) AND {UNDER_LEASE_CAP} AS may_lease,
           coalesce(m.honeypot_due_in, CASE WHEN pr.honeypot_rate > 0 THEN {
    honeypot_gap_sql(u="%(first_u)s", rate="pr.honeypot_rate", first=True)
} END) AS due_in
    FROM annotation_membership m JOIN annotation_project pr ON pr.id = m.project_id
    WHERE m.project_id = %(project)s AND m.user_id = %(user)s
"""

#: Open honeypots in their order, along pair_honeypot_serving_idx: branch 0 when one is due, else
#: branch 2 (after all work: served only when nothing else is left). They are read whether or not
#: one is due, and the windowed statement leaves branch 2 out only when picking: the statement then
#: does the same work either way, so its time does not tell a honeypot is coming (a condition on
#: being due here made it 0.9 ms not due against 1.6 ms due; bench/RESULTS.md, lease_timing).
HONEYPOT_CANDIDATES = f"""
    SELECT p.id, p.priority, p.kind_rank, p.remaining,
           CASE WHEN (SELECT sched.rate > 0 AND sched.due_in <= 0 FROM sched) THEN 0 ELSE 2 END AS branch
    FROM annotation_pair p
    WHERE p.project_id = %(project)s AND p.state = 'open' AND p.kind = 'honeypot'
      AND (SELECT sched.may_lease FROM sched)
    {CANDIDATE_CHECKS}
    ORDER BY p.priority DESC, p.remaining, p.id
"""


#: When the lease `{a}` of pair `{p}` could have played through once: the longer clip's duration times
#: WATCH_TOLERANCE after it could start playing (its watch_from, else when it was leased).
WATCHED_AT = (
    """coalesce({a}.watch_from, {a}.leased_at) + make_interval(secs => """
    + str(WATCH_TOLERANCE)
    + """ * coalesce(
    (SELECT max(c.duration_s) FROM annotation_clip c WHERE c.segment_id IN ({p}.segment_a_id, {p}.segment_b_id)), 0))"""
)

#: When the new lease's pair can start playing, if later than now: once the annotator's other live leases on
#: the project could have played through (rules.watch_from_after). A page holds the pair on screen and one
#: fetched ahead, and only the one on screen plays: without this, one watching time would buy two answers.
WATCH_FROM = f"""(SELECT nullif(greatest(now(), max({WATCHED_AT.format(a="l", p="lp")})), now())
    FROM annotation_assignment l JOIN annotation_pair lp ON lp.id = l.pair_id
    WHERE l.annotator_id = %(user)s AND l.state = 'live' AND l.expires_at >= now() AND lp.project_id = %(project)s)"""


def lease_sql(window: int, *, walk: int, soft_commit: bool, last_resort: bool, sample: int = 0) -> str:
    """The lease statement over the first `window` candidate pairs of each branch, in serving order.

    walk: the work pairs read in serving order (at most; `window` candidates among them).

    last_resort: the second, wider statement. Besides the best pairs it reads the last `walk` of
    the serving order and, when `sample` > 0, `sample` pairs in id order from a random one (up to
    LEASE_FAR_WINDOW candidates each: they stop as soon as they have found that many), so that an annotator who has seen the first `walk` pairs still
    finds work at a bounded cost; and a honeypot that is not due may be picked, after every due
    honeypot and all work (it serves honeypots when no work is left for the annotator).

    soft_commit: the statement is its own transaction and commits without waiting for the
    WAL flush (synchronous_commit off for this transaction only). A lease is soft state: if
    PostgreSQL crashed in the few hundred milliseconds before the flush, the lease would be
    gone and its slot free, and the annotator's answer would be refused as not leased. The
    judgement is committed durably.

    Read the annotator's honeypot schedule; pick the best free slot among the candidates (a due
    honeypot first, then work, then, in the statement over all candidates, any honeypot) and lock
    it (SKIP LOCKED: PostgreSQL re-checks its conditions under the lock), expire the lease it
    replaces, insert the new lease, take the slot, count down the schedule and return the media:
    one round trip. The uncorrelated membership test runs once; when it fails nothing is returned
    and the caller finds out why on the slow path.
    """
    # Always a LIMIT: PostgreSQL then walks the serving indexes in order and stops, instead of
    # testing every open pair and sorting them (2.0-2.4 s at a million pairs, issue 18). The work
    # walks are bounded by rows read, not by candidates found (walked_sql); the honeypots' walk is
    # bounded by the honeypot pool. The first statement serves honeypots only when one is due; the
    # wide one also as the last resort. (The LIMIT keeps PostgreSQL from pushing the condition
    # into the branch.)
    limit = f"LIMIT {int(window)}"
    served = "" if last_resort else "AND cand.branch <> 2"
    work = [walked_sql(SERVING_ROWS, walk=walk, window=window)]
    if last_resort:
        work.append(walked_sql(TAIL_ROWS, walk=walk, window=LEASE_FAR_WINDOW))
        if sample > 0:
            work.append(walked_sql(SAMPLE_ROWS.format(walk=int(sample)), walk=sample, window=LEASE_FAR_WINDOW))
    start = f"), start AS ({START}\n" if last_resort and sample > 0 else ""
    legs = "\n    UNION ALL\n    ".join(f"({leg})" for leg in work)
    return f"""
WITH sched AS ({SCHEDULE}
{start}), cand AS (
    ({HONEYPOT_CANDIDATES} {limit})
    UNION ALL
    {legs}
), pick AS (
    SELECT s.id AS slot_id, s.pair_id, s.holder_id AS old_holder, cand.branch
    FROM cand JOIN annotation_slot s ON s.pair_id = cand.id
    WHERE {FREE_SLOT} {served}
    ORDER BY cand.branch, cand.priority DESC, cand.kind_rank, cand.remaining, cand.id, s.number
    LIMIT 1
    FOR UPDATE OF s SKIP LOCKED
)""" + (LEASE_TAIL.replace("FROM lease\n", "FROM lease\nCROSS JOIN soft\n") if soft_commit else LEASE_TAIL)


#: A small window finds a slot almost always. When it finds none (every candidate in it locked by
#: other annotators' leases in flight, or no work left for this annotator within the walk), the
#: statement is run again over a wide window and longer walks, with honeypots that are not due as
#: the last resort. Only more than LEASE_WIDE_WINDOW of the best candidates locked at one instant
#: (as many leases in flight on one project) make a lease come back empty while work is left
#: within the walks; beyond them, the random stretch finds a pair the annotator has not seen with
#: a chance that grows with how many are left (docs/adr/0036-lease-walks-are-bounded.md).
LEASE_WINDOW = 16
LEASE_WIDE_WINDOW = 512
#: Work pairs the first statement reads at most, and each of the wide statement's three walks.
LEASE_WALK = 1024
LEASE_WIDE_WALK = 8192
#: Candidates the wide statement's walks from the end and from a random pair stop at.
LEASE_FAR_WINDOW = 4

LEASE_TAIL = (
    """, expire AS (
    UPDATE annotation_assignment a SET state = 'expired'
    FROM pick WHERE a.id = pick.old_holder AND a.state = 'live'
), lease AS (
    INSERT INTO annotation_assignment (pair_id, annotator_id, token, left_is_a, state, leased_at, watch_from, expires_at)
    SELECT pick.pair_id, %(user)s, %(token)s, %(left_is_a)s, 'live', now(), """
    + WATCH_FROM
    + """,
           now() + pr.lease_minutes * interval '1 minute'
    FROM pick JOIN annotation_project pr ON pr.id = %(project)s
    RETURNING id, pair_id, token, left_is_a, expires_at
), hold AS (
    UPDATE annotation_slot s SET holder_id = lease.id, lease_expires_at = lease.expires_at
    FROM lease, pick WHERE s.id = pick.slot_id
), schedule AS (
    -- rules.honeypot_due_in_after: a honeypot served, or one due, starts a new gap; other pairs count down.
    UPDATE annotation_membership m SET honeypot_due_in = CASE
        WHEN pick.branch <> 1 OR sched.due_in <= 0 THEN """
    + honeypot_gap_sql(u="%(gap_u)s", rate="sched.rate", first=False)
    + """
        ELSE sched.due_in - 1 END
    FROM sched, pick WHERE m.id = sched.membership_id AND sched.rate > 0
), soft AS (
    SELECT set_config('synchronous_commit', 'off', true) AS setting
)
SELECT lease.id, lease.token, lease.pair_id, lease.left_is_a, lease.expires_at,
       ca.video, ca.poster, cb.video, cb.poster, ca.fps, ca.duration_s, ca.n_frames
FROM lease
JOIN annotation_pair p ON p.id = lease.pair_id
JOIN annotation_clip ca ON ca.segment_id = p.segment_a_id
JOIN annotation_clip cb ON cb.segment_id = p.segment_b_id
"""
)
#: (window, wide) statements, by whether the lease may commit without waiting for the flush.
LEASE_SQL = {
    soft: (
        lease_sql(LEASE_WINDOW, walk=LEASE_WALK, soft_commit=soft, last_resort=False),
        lease_sql(LEASE_WIDE_WINDOW, walk=LEASE_WIDE_WALK, soft_commit=soft, last_resort=True, sample=LEASE_WIDE_WALK),
    )
    for soft in (True, False)
}


#: The top count and the strict plurality of a pair's vote counts va, vb, ve, vc (NULL on a
#: tie at the top): aggregation.majority in SQL, can't tell winning as 'incomparable'.
PLURALITY = """greatest(va, vb, ve, vc) AS top,
    CASE WHEN va > greatest(vb, ve, vc) THEN 'a' WHEN vb > greatest(va, ve, vc) THEN 'b'
         WHEN ve > greatest(va, vb, vc) THEN 'equal' WHEN vc > greatest(va, vb, ve) THEN 'incomparable'
    END AS outcome"""

#: Store the Preference of the pairs in {src} (id, outcome, va, vb, ve, vc, top, n) that this
#: statement closed, as pair_aggregate does (a pair aggregated again keeps its row).
PREFERENCE_UPSERT = (
    """INSERT INTO annotation_preference (pair_id, outcome, mu_a, votes_a, votes_b, votes_equal,
                                       votes_cant_tell, agreement, method, created_at)
    SELECT {src}.id, {src}.outcome, CASE {src}.outcome """
    + MU_CASE
    + """ END,
           {src}.va, {src}.vb, {src}.ve, {src}.vc, {src}.top::float8 / {src}.n, 'majority', now()
    FROM {src} WHERE {src}.state = 'complete' AND {src}.outcome IS NOT NULL AND {src}.votes = {src}.n
      AND {src}.kind <> 'honeypot'
    ON CONFLICT (pair_id) DO UPDATE SET outcome = EXCLUDED.outcome, mu_a = EXCLUDED.mu_a,
        votes_a = EXCLUDED.votes_a, votes_b = EXCLUDED.votes_b, votes_equal = EXCLUDED.votes_equal,
        votes_cant_tell = EXCLUDED.votes_cant_tell, agreement = EXCLUDED.agreement, method = EXCLUDED.method"""
)

#: This vote completes the pair, judged on the pair row as updated (the newest version, after
#: waiting for any vote in flight): a production or overlap pair, still open, that reaches its
#: required votes with a strict plurality, and whose votes are exactly the judgements counted
#: (else a vote committed after this statement's snapshot is missing from the tally).
COMPLETES = (
    "w.outcome IS NOT NULL AND x.kind <> 'honeypot' AND x.state = 'open' "
    "AND x.votes + 1 = w.n AND x.votes + 1 >= x.required_votes"
)

#: The account is a synthetic annotator (exempt from the watching and speed rules).
IS_SYNTHETIC = f"""EXISTS (
    SELECT 1 FROM {get_user_model().groups.through._meta.db_table} ug JOIN auth_group g ON g.id = ug.group_id
    WHERE ug.user_id = %(user)s AND g.name = '{SYNTHETIC_ANNOTATOR}')"""

#: The lease `a` of pair `p` is answered before both clips could have played through once (rules.answer_too_early).
TOO_EARLY = f"""now() < {WATCHED_AT.format(a="a", p="p")}"""


#: rules.answer_too_fast, for the speed check: only a project that checks speed reads the clips
#: or the groups, and only for an answer reported faster than min_decision_ms or early.
TOO_FAST = f"""CASE WHEN pr.too_fast_window > 0 AND (%(ms)s::int < pr.min_decision_ms OR {TOO_EARLY})
         THEN NOT {IS_SYNTHETIC} ELSE false END"""

#: The common case in one round trip: the lease is live and still holds its slot, the
#: annotator may work, and (where the project requires watching) the clips had time to play once. Fill the slot, insert the judgement (screen answer mapped to segment
#: terms), close the lease and count the vote; and when this is the vote
#: that completes a production or overlap pair with a clear majority, store its Preference
#: and close the pair in the same statement (the majority rule of aggregation.majority and
#: aggregation.pair_aggregate, in SQL). Anything else returns no row and the caller takes the
#: slow path, which knows how to explain or handle it. A vote that met another one in flight
#: (see COMPLETES) is aggregated by AGGREGATE_SQL right after; a split or a honeypot is left to
#: pair_vote_follow_up, which reads again under the pair's lock.
SUBMIT_SQL = f"""
WITH a AS (
    SELECT a.id, a.pair_id, a.left_is_a, a.expires_at, {TOO_FAST} AS too_fast
    FROM annotation_assignment a
    JOIN annotation_pair p ON p.id = a.pair_id
    JOIN annotation_project pr ON pr.id = p.project_id
    WHERE a.token = %(token)s AND a.annotator_id = %(user)s AND a.state = 'live'
      AND p.state = 'open' AND p.kind = ANY(%(kinds)s) AND pr.status = 'active'
      AND EXISTS ({MAY_WORK.format(project="p.project_id")})
      AND (NOT pr.require_watching OR NOT ({TOO_EARLY}) OR {IS_SYNTHETIC})
), slot AS (
    UPDATE annotation_slot s SET filled = true, holder_id = NULL, lease_expires_at = NULL
    FROM a WHERE s.holder_id = a.id AND NOT s.filled
    RETURNING s.id, s.pair_id
), j AS (
    INSERT INTO annotation_judgement (pair_id, slot_id, annotator_id, assignment_id, choice, left_is_a,
                                      decision_ms, client_id, late, flagged, created_at)
    SELECT slot.pair_id, slot.id, %(user)s, a.id,
           CASE %(choice)s WHEN 'left' THEN CASE WHEN a.left_is_a THEN 'a' ELSE 'b' END
                           WHEN 'right' THEN CASE WHEN a.left_is_a THEN 'b' ELSE 'a' END
                           ELSE %(choice)s END,
           a.left_is_a, %(ms)s, %(client)s, a.expires_at < now(), false, now()
    FROM slot, a
    RETURNING id, pair_id, assignment_id, choice
), done AS (
    UPDATE annotation_assignment x SET state = 'submitted' FROM j WHERE x.id = j.assignment_id
), tally AS (
    -- The pair's earlier votes in this statement's snapshot (its own judgement is not visible yet).
    SELECT count(*) AS n, count(*) FILTER (WHERE t.choice = 'a') AS va, count(*) FILTER (WHERE t.choice = 'b') AS vb,
           count(*) FILTER (WHERE t.choice = 'equal') AS ve, count(*) FILTER (WHERE t.choice = 'cant_tell') AS vc
    FROM annotation_judgement t WHERE t.pair_id = (SELECT pair_id FROM a) AND {COUNTED.format(j="t")}
), v AS (
    SELECT j.pair_id, tally.n + 1 AS n,
           tally.va + (j.choice = 'a')::int AS va, tally.vb + (j.choice = 'b')::int AS vb,
           tally.ve + (j.choice = 'equal')::int AS ve, tally.vc + (j.choice = 'cant_tell')::int AS vc
    FROM j, tally
), w AS (
    SELECT v.*, {PLURALITY} FROM v
), p AS (
    UPDATE annotation_pair x SET votes = x.votes + 1,
        state = CASE WHEN {COMPLETES} THEN 'complete' ELSE x.state END,
        completed_at = CASE WHEN {COMPLETES} THEN now() ELSE x.completed_at END
    FROM w WHERE x.id = w.pair_id
    RETURNING x.id, x.votes, x.required_votes, x.kind, x.project_id, x.state, w.*
), pref AS (
    {PREFERENCE_UPSERT.format(src="p")}
)
SELECT j.id, p.id, p.votes, p.required_votes, p.kind, p.project_id, p.state, a.too_fast FROM j, p, a
"""


#: Aggregate a pair that has all its votes in one statement, with a fresh snapshot: what the
#: submit statement leaves to pair_vote_follow_up when its tally missed a vote committed while
#: it waited for the pair (votes in flight on one pair are common: its slots are leased together).
#: Closes the pair only under the same conditions as the submit statement, judged on the pair row
#: as updated; a split or a honeypot returns no row and goes to pair_vote_follow_up.
AGGREGATE_SQL = f"""
WITH v AS (
    SELECT %(pair)s::bigint AS pair_id, count(*) AS n, count(*) FILTER (WHERE t.choice = 'a') AS va,
           count(*) FILTER (WHERE t.choice = 'b') AS vb, count(*) FILTER (WHERE t.choice = 'equal') AS ve,
           count(*) FILTER (WHERE t.choice = 'cant_tell') AS vc
    FROM annotation_judgement t WHERE t.pair_id = %(pair)s AND {COUNTED.format(j="t")}
), w AS (
    SELECT v.*, {PLURALITY} FROM v
), p AS (
    UPDATE annotation_pair x SET state = 'complete', completed_at = now()
    FROM w WHERE x.id = w.pair_id AND w.outcome IS NOT NULL AND x.kind <> 'honeypot' AND x.state = 'open'
      AND x.votes = w.n AND x.votes >= x.required_votes
    RETURNING x.id, x.votes, x.kind, x.state, x.project_id, w.n, w.va, w.vb, w.ve, w.vc, w.top, w.outcome
), pref AS (
    {PREFERENCE_UPSERT.format(src="p")}
)
SELECT p.project_id FROM p
"""
