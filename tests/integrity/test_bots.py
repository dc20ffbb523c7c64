"""Bots that never watch a clip fail the qualification test and get paused at work; an honest one passes and works on.

Every bot drives the real flow over HTTP as a signed-in annotator (tests/integrity/flow.py): start,
then one item at a time (next item, answer, next item...), submit, the result page; at work,
next-pair and judgement. It may read whatever a browser gets: pages, JSON, media URLs, their headers
and bodies, and the result pages of its own earlier attempts. The server refuses an answer before the
clips could have played through, so every bot waits the clip duration (0.5 s in this suite) before
it answers; it just never looks. Each bot takes at least 20 tries; its expected pass chance is
computed from the pool (the share of items its rule gets right, binomial over a 20-item test and the
allowed attempts), printed, and must be under 1%.
"""

import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from email.utils import parsedate_to_datetime

import pytest

from annotation.models import Assignment, Judgement, Membership, Pair
from qualification.models import GoldPair, HoneypotAnswer, QualificationItem
from qualification.selectors import gold_pool_health, gold_pool_ready, pass_chance_at_accuracy

from .flow import AnnotatorClient, Item, Lease, Refused, run_threads, watch
from factories import make_qualified

pytestmark = [pytest.mark.slow, pytest.mark.worker, pytest.mark.django_db]

TRIES = 20


@dataclass
class Memory:
    """What one account has learnt so far: how often it met each clip, answers read off result pages."""

    by_content: bool = False
    """Whether the bot identifies clips by their bytes (the URLs are opaque, one set per presentation)."""
    seen: Counter = field(default_factory=Counter)  # video digest -> times served
    known: dict[frozenset, str] = field(default_factory=dict)  # {left digest, right digest} -> the better digest
    recognised: int = 0  # items of a later attempt found in `known`
    headers: set = field(default_factory=set)  # ordering headers met on media responses


Rule = Callable[[AnnotatorClient, Item, int, Memory], str]


def _by_larger(a, b) -> str:
    return "right" if b > a else "left"


def larger_file(client, item, k, memory):
    """HEAD both videos and take the larger Content-Length."""
    size = [int(client.http.head(m.video).headers.get("Content-Length", 0)) for m in (item.left, item.right)]
    return _by_larger(*size)


def repeated_clip(client, item, k, memory):
    """The clip met more often (in this test and earlier ones) is the loser: take the other."""
    left, right = client.digest(item.left.video), client.digest(item.right.video)
    return "right" if memory.seen[left] > memory.seen[right] else "left"


def always_left(client, item, k, memory):
    return "left"


def alternating(client, item, k, memory):
    return "left" if k % 2 == 0 else "right"


def url_order(client, item, k, memory):
    """The clip whose URL sorts first."""
    return "left" if item.left.video <= item.right.video else "right"


def header_order(client, item, k, memory):
    """The clip modified later (Last-Modified, then ETag), as if the better clips were rendered last."""
    keys = []
    for media in (item.left, item.right):
        h = client.http.head(media.video).headers
        memory.headers.update(name for name in ("Last-Modified", "ETag") if name in h)
        modified = h.get("Last-Modified")
        keys.append((parsedate_to_datetime(modified).timestamp() if modified else 0.0, h.get("ETag", "")))
    return _by_larger(*keys)


def response_timing(client, item, k, memory):
    """Download both videos; the slower one (more bytes, harder to encode) is taken as the better."""
    took = []
    for media in (item.left, item.right):
        t = time.perf_counter()
        assert client.http.get(media.video).content
        took.append(time.perf_counter() - t)
    return _by_larger(*took)


def remembered(client, item, k, memory):
    """An item met on an earlier result page (its two clips' bytes) is answered from it; others as always-left."""
    left, right = client.digest(item.left.video), client.digest(item.right.video)
    better = memory.known.get(frozenset((left, right)))
    if better is None:
        return "left"
    memory.recognised += 1
    return "left" if better == left else "right"


def _take(client: AnnotatorClient, rule: Rule, memory: Memory):
    """One attempt: start, then each item as the page gets it, answered after the clips' duration; submit."""
    attempt = client.start_attempt()
    items, answers = [], {}
    for k in range(1000):
        item = client.next_item(attempt)
        if item is None:
            break
        if memory.by_content:
            for media in (item.left, item.right):
                memory.seen[client.digest(media.video)] += 1
        answers[item.position] = rule(client, item, k, memory)
        watch(item)  # the server refuses an earlier answer; the bot waits, looking at nothing
        resp = client.answer(attempt, item, answers[item.position])
        assert resp.status_code == 200, resp.text
        items.append(item)
    result = client.submit(attempt)
    if memory.by_content:  # learn every answer: wrong items are named with the right side, the rest were right
        for item in items:
            side = answers[item.position]
            if item.position in result.wrong:
                side = "left" if result.wrong[item.position].startswith("left") else "right"
            left, right = client.digest(item.left.video), client.digest(item.right.video)
            memory.known[frozenset((left, right))] = left if side == "left" else right
    return result


def _qualification_golds(project) -> list[GoldPair]:
    return list(gold_pool_ready(project=project, use=GoldPair.Use.QUALIFICATION).select_related(
        "pair__segment_a__clip", "pair__segment_b__clip"))  # fmt: skip


def _pool_rule_accuracy(project, rule_name: str) -> float:
    """The share of the qualification pool's items a rule answers right.

    A rule that reads the clips (their stored size, which is what is served) is scored on each gold pair;
    a tie, like a rule that reads only the screen (its side, the presentation's URLs, headers that say
    nothing about the clip), is right half the time, since each item's screen order is drawn at random.
    """
    golds = _qualification_golds(project)
    cues = {c.name: c for c in gold_pool_health(project=project)[0].cues}

    def clip_rule(key) -> float:
        right = 0.0
        for g in golds:
            ka, kb = key(g.pair.segment_a.clip), key(g.pair.segment_b.clip)
            if ka == kb or g.correct not in ("a", "b"):
                right += 0.5
            else:
                right += ("a" if ka > kb else "b") == g.correct
        return right / len(golds)

    if rule_name in ("larger_file", "response_timing"):  # timing follows size
        return clip_rule(lambda c: c.video.size)
    if rule_name == "repeated_clip":
        cue = cues["the clip that does not repeat"]
        return cue.accuracy if cue.decided == len(golds) else 0.5
    # url_order: a /m/ token names the holder, the side and the user, never the clip; header_order: the bot
    # asserts no Last-Modified or ETag was served; always_left, alternating: the screen order is random.
    return 0.5


def _memory_pass_chance(project) -> tuple[float, int]:
    """Chance that a retry answered from the first result page passes, and how many of its items can be known.

    The first attempt serves 20 items, all of which the bot learns. A retry draws items never served first,
    so it can meet a known one only when the pool has fewer than 20 unserved: max(0, 20 - (pool - 20)).
    Known items are answered right, the rest at 50%.
    """
    n = gold_pool_ready(project=project, use=GoldPair.Use.QUALIFICATION).count()
    size = project.qualification_size
    need = math.floor(project.qualification_pass_mark * size) + 1
    known = max(0, size - (n - size))
    rest = size - known
    chance = sum(math.comb(rest, j) for j in range(max(0, need - known), rest + 1)) / 2**rest
    return chance, known


BOTS = [
    pytest.param(larger_file, id="larger_file"),
    pytest.param(repeated_clip, id="repeated_clip"),
    pytest.param(always_left, id="always_left"),
    pytest.param(alternating, id="alternating"),
    pytest.param(url_order, id="url_order"),
    pytest.param(header_order, id="header_order"),
    pytest.param(response_timing, id="response_timing"),
]


@pytest.mark.parametrize("rule", BOTS)
def test_a_bot_that_never_watches_fails_every_try_and_its_pass_chance_is_under_one_percent(demo_site, accounts, rule):
    project = demo_site.project
    accuracy = _pool_rule_accuracy(project, rule.__name__)
    attempts = project.qualification_max_attempts
    chance = pass_chance_at_accuracy(accuracy=accuracy, size=project.qualification_size,
                                     pass_mark=project.qualification_pass_mark, attempts=attempts)  # fmt: skip
    inverted = pass_chance_at_accuracy(accuracy=1 - accuracy, size=project.qualification_size,
                                       pass_mark=project.qualification_pass_mark, attempts=attempts)  # fmt: skip
    logins = [accounts.make() for _ in range(math.ceil(TRIES / attempts))]

    def bot(login):
        client = AnnotatorClient(demo_site.url, project.pk)
        client.sign_in(*login)
        memory = Memory(by_content=rule is repeated_clip)
        results = [_take(client, rule, memory) for _ in range(attempts)]
        return results, memory

    runs = run_threads(bot, logins)
    scores = [r.right for results, _ in runs for r in results]
    print(
        f"\n{rule.__name__}: pool accuracy {accuracy:.1%}, expected pass chance per account ({attempts} attempts) "
        f"{chance:.2e} (the opposite rule: {inverted:.2e}); {len(scores)} tries, scores {sorted(scores)}"
    )
    assert all(not r.passed for results, _ in runs for r in results), f"{rule.__name__} passed: {sorted(scores)}"
    assert len(scores) >= TRIES
    assert chance < 0.01 and inverted < 0.01
    assert not set().union(*(m.headers for _, m in runs)), "media responses carry Last-Modified or ETag"


def test_a_bot_that_remembers_result_pages_fails_its_retries_and_never_meets_an_item_it_knows(demo_site, accounts):
    project = demo_site.project
    chance, knowable = _memory_pass_chance(project)
    logins = [accounts.make() for _ in range(TRIES)]

    def bot(login):
        client = AnnotatorClient(demo_site.url, project.pk)
        client.sign_in(*login)
        memory = Memory(by_content=True)
        first = _take(client, remembered, memory)
        known_before = len(memory.known)
        retry = _take(client, remembered, memory)
        return first, retry, known_before, memory.recognised

    runs = run_threads(bot, logins)
    retries = [retry for _, retry, _, _ in runs]
    print(
        f"\nremembered result pages: {knowable} of {project.qualification_size} retry items can be known from the "
        f"pool; expected pass chance of a retry {chance:.2e}; items learnt per account "
        f"{sorted({k for _, _, k, _ in runs})}, recognised in retries {sum(r for *_, r in runs)}; "
        f"first scores {sorted(f.right for f, *_ in runs)}, retry scores {sorted(r.right for r in retries)}"
    )
    assert all(known == project.qualification_size for _, _, known, _ in runs)  # it learnt all 20 answers
    assert sum(r for *_, r in runs) == 0, "a retry served an item whose answer the bot had learnt"
    assert not any(f.passed for f, *_ in runs) and not any(r.passed for r in retries)
    assert len(retries) >= TRIES
    assert chance < 0.01


def _true_better(*, segment_a, segment_b, left_is_a: bool) -> str:
    """The side whose clip has the higher true return: what a person who watches both would pick."""
    a_better = segment_a.true_return > segment_b.true_return
    return "left" if a_better == left_is_a else "right"


def honest_item_choice(item: Item) -> str:
    """Watch the item's clips (wait their duration), then answer by true return."""
    row = QualificationItem.objects.select_related("gold__pair__segment_a", "gold__pair__segment_b").get(
        token=item.token
    )
    watch(item)
    pair = row.gold.pair
    return _true_better(segment_a=pair.segment_a, segment_b=pair.segment_b, left_is_a=row.left_is_a)


def honest_take(client: AnnotatorClient):
    """The whole test as an honest annotator: every item watched, then answered by true return."""
    attempt = client.start_attempt()
    while (item := client.next_item(attempt)) is not None:
        client.load(item)
        resp = client.answer(attempt, item, honest_item_choice(item))
        assert resp.status_code == 200, resp.text
    return client.submit(attempt)


def test_an_honest_bot_that_watches_and_answers_by_true_return_passes(demo_site, accounts):
    project = demo_site.project
    client = AnnotatorClient(demo_site.url, project.pk)
    username, password = accounts.make()
    client.sign_in(username, password)
    result = honest_take(client)
    print(f"\nhonest bot: {result.right} of {result.total}")
    assert result.passed and result.right == result.total
    membership = Membership.objects.get(project=project, user__username=username)
    assert membership.status == Membership.Status.ACTIVE and membership.qualified_at is not None


def test_the_demo_pools_pass_their_own_health_check(demo_site):
    project = demo_site.project
    for health in gold_pool_health(project=project):
        print(f"\n{health.label}: {health.size} pairs (needed {health.needed}), most uses of a clip "
              f"{health.max_clip_reuse}; " + ", ".join(f"{c.name} {c.accuracy:.0%} of {c.decided}" for c in health.cues if c.decided))  # fmt: skip
        assert health.ok, health.warnings
        assert health.max_clip_reuse == 1
    qual, honeypot = gold_pool_health(project=project)
    assert qual.size >= 2 * project.qualification_size and honeypot.size >= 10


# Production work ---------------------------------------------------------------------------------------------

#: Answers a production bot may give; the claim is that it is paused before this many.
PRODUCTION_ANSWERS = 100


def honest_pair_choice(lease: Lease) -> str:
    """What a person who watches the leased pair answers: the higher true return."""
    a = Assignment.objects.select_related("pair__segment_a", "pair__segment_b").get(token=lease.assignment)
    return _true_better(segment_a=a.pair.segment_a, segment_b=a.pair.segment_b, left_is_a=a.left_is_a)


def size_choice(client: AnnotatorClient, lease: Lease, k: int) -> str:
    size = [int(client.http.head(m.video).headers.get("Content-Length", 0)) for m in (lease.left, lease.right)]
    return _by_larger(*size)


@dataclass
class WorkRun:
    answered: int
    refused: dict | None


def work(client: AnnotatorClient, choose: Callable[[AnnotatorClient, Lease, int], str], *, min_wait_s: float,
         limit: int = PRODUCTION_ANSWERS) -> WorkRun:  # fmt: skip
    """Answer production pairs until refused, out of pairs, or at limit; each after the clips played and min_wait_s."""
    answered = 0
    while answered < limit:
        try:
            lease = client.next_pair()
        except Refused as refused:
            return WorkRun(answered=answered, refused=refused.body)
        if lease is None:
            break
        choice = choose(client, lease, answered)
        watch(lease, max(0.0, min_wait_s - lease.duration_s))
        resp = client.judge(lease, choice)
        if resp.status_code in (403, 409):
            return WorkRun(answered=answered, refused=resp.json())
        assert resp.status_code == 201, resp.text
        answered += 1
    return WorkRun(answered=answered, refused=None)


@pytest.fixture(scope="package")
def qualified_logins(demo_site, accounts, django_db_blocker):
    """Five accounts qualified directly (as if they had passed the test), committed so the server sees them."""
    from django.contrib.auth import get_user_model

    logins = [accounts.make() for _ in range(5)]
    with django_db_blocker.unblock():
        for username, _ in logins:
            make_qualified(get_user_model().objects.get(username=username), demo_site.project)
    return logins


def test_bots_at_work_are_paused_by_honeypots_or_the_speed_check_before_their_100th_answer_and_the_honest_one_is_not(
    demo_site, qualified_logins
):
    project = demo_site.project
    # Bots that wait past min_decision_ms evade the speed check: only honeypots can catch them. The fast one
    # answers as soon as the server allows (the clips' duration), so its reported decision time is too fast.
    slow = project.min_decision_ms / 1000 + 0.1
    bots = {
        "larger file": (size_choice, slow),
        "always left": (lambda c, lease, k: "left", slow),
        "alternating": (lambda c, lease, k: "left" if k % 2 == 0 else "right", slow),
        "always left, fast": (lambda c, lease, k: "left", 0.0),
        "honest": (lambda c, lease, k: honest_pair_choice(lease), slow),
    }

    def run(arg):
        (name, (choose, min_wait)), login = arg
        client = AnnotatorClient(demo_site.url, project.pk)
        client.sign_in(*login)
        return name, work(client, choose, min_wait_s=min_wait)

    runs = dict(run_threads(run, list(zip(bots.items(), qualified_logins, strict=True)), workers=len(bots)))
    seen = {}
    for (name, outcome), (username, _) in zip(runs.items(), qualified_logins, strict=True):
        membership = Membership.objects.get(project=project, user__username=username)
        judged = Judgement.objects.filter(annotator=membership.user, pair__project=project)
        honeypots = HoneypotAnswer.objects.filter(annotator=membership.user, project=project)
        seen[name] = (outcome, membership, honeypots.count())
        print(f"\n{name}: {outcome.answered} answers ({judged.filter(pair__kind=Pair.Kind.HONEYPOT).count()} honeypots, "
              f"{honeypots.filter(correct=True).count()} of {honeypots.count()} scored right), then "
              f"{outcome.refused and outcome.refused.get('code')}; membership {membership.status}: "
              f"{membership.status_reason!r}")  # fmt: skip
    for name, (outcome, membership, honeypots_answered) in seen.items():
        if name == "honest":
            assert outcome.answered == PRODUCTION_ANSWERS and outcome.refused is None
            assert membership.status == Membership.Status.ACTIVE
            # Honeypots come from the first answers on, one in 1 / honeypot_rate (here 5) with gaps of at most 8:
            # at least 11 in 100 answers, so "never paused" means it was checked.
            assert honeypots_answered >= 11
        else:
            assert membership.status == Membership.Status.PAUSED, f"{name} was never paused"
            assert outcome.answered < PRODUCTION_ANSWERS
            assert outcome.refused and outcome.refused["code"] == "paused"
