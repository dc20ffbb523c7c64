"""Bots that never watch a clip fail the qualification test on the demo's gold pool; an honest one passes.

Every bot drives the real flow over HTTP as a signed-in annotator (tests/integrity/flow.py) and may
read whatever a browser gets: pages, JSON, media URLs, their headers and bodies, and the result pages
of its own earlier attempts. Each bot takes at least 20 tries; its expected pass chance is computed
from the pool (the share of items its rule gets right, binomial over a 20-item test and the allowed
attempts), printed, and must be under 1%.
"""

import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from email.utils import parsedate_to_datetime
from urllib.parse import urlparse

import pytest
from django.conf import settings

from annotation.models import Clip
from qualification.models import GoldPair
from qualification.selectors import gold_pool_health, gold_pool_ready, pass_chance_at_accuracy

from .flow import AnnotatorClient, Item

pytestmark = [pytest.mark.slow, pytest.mark.worker, pytest.mark.django_db]

TRIES = 20


@dataclass
class Memory:
    """What one account has learnt so far: clip URL counts, and answers read off result pages."""

    seen: Counter = field(default_factory=Counter)
    known: dict[frozenset, str] = field(default_factory=dict)  # {left url, right url} -> the better clip's url


Rule = Callable[[AnnotatorClient, Item, int, Memory], str]


def _by_larger(a: float, b: float) -> str:
    return "right" if b > a else "left"


def larger_file(client, item, k, memory):
    """HEAD both videos and take the larger Content-Length."""
    size = [int(client.http.head(url).headers.get("Content-Length", 0)) for url in (item.left, item.right)]
    return _by_larger(*size)


def repeated_clip(client, item, k, memory):
    """The clip seen more often (in this test and earlier ones) is the loser: take the other."""
    return "right" if memory.seen[item.left] > memory.seen[item.right] else "left"


def always_left(client, item, k, memory):
    return "left"


def alternating(client, item, k, memory):
    return "left" if k % 2 == 0 else "right"


def url_order(client, item, k, memory):
    """The clip whose URL sorts first."""
    return "left" if item.left <= item.right else "right"


def header_order(client, item, k, memory):
    """The clip modified later (Last-Modified, then ETag), as if the better clips were rendered last."""
    keys = []
    for url in (item.left, item.right):
        h = client.http.head(url).headers
        modified = h.get("Last-Modified")
        keys.append((parsedate_to_datetime(modified).timestamp() if modified else 0.0, h.get("ETag", "")))
    return _by_larger(*keys)


def response_timing(client, item, k, memory):
    """Download both videos; the slower one (more bytes, harder to encode) is taken as the better."""
    took = []
    for url in (item.left, item.right):
        t = time.perf_counter()
        assert client.http.get(url).content
        took.append(time.perf_counter() - t)
    return _by_larger(*took)


def remembered(client, item, k, memory):
    """An item seen on an earlier result page is answered from it; others as always-left."""
    better = memory.known.get(frozenset((item.left, item.right)))
    if better is None:
        return "left"
    return "left" if better == item.left else "right"


def _take(client: AnnotatorClient, rule: Rule, memory: Memory):
    take_url, items = client.start_attempt()
    for item in items:
        memory.seen[item.left] += 1
        memory.seen[item.right] += 1
    answers = {}
    for k, item in enumerate(items):
        answers[item.position] = rule(client, item, k, memory)
        client.answer(item, answers[item.position])
    result = client.submit(take_url)
    for item in items:  # learn every answer: wrong items are named with the right side, the rest were right
        if item.position in result.wrong:
            side = "left" if result.wrong[item.position].startswith("left") else "right"
        else:
            side = answers[item.position]
        memory.known[frozenset((item.left, item.right))] = item.left if side == "left" else item.right
    return result


def _pool_rule_accuracy(project, rule_name: str) -> float:
    """The share of the qualification pool's items a clip-property rule answers right (side rules: 0.5)."""
    golds = list(gold_pool_ready(project=project, use=GoldPair.Use.QUALIFICATION).select_related(
        "pair__segment_a__clip", "pair__segment_b__clip"))  # fmt: skip
    cues = {c.name: c for c in gold_pool_health(project=project)[0].cues}

    def clip_rule(key) -> float:
        right = decided = 0
        for g in golds:
            ka, kb = key(g.pair.segment_a.clip), key(g.pair.segment_b.clip)
            if ka == kb or g.correct not in ("a", "b"):
                right += 0.5  # the bot answers left or right at random with respect to A and B
            else:
                right += ("a" if ka > kb else "b") == g.correct
            decided += 1
        return right / decided

    if rule_name in ("larger_file", "response_timing"):  # timing follows size
        return clip_rule(lambda c: c.video.size)
    if rule_name == "header_order":
        return clip_rule(lambda c: c.video.storage.get_modified_time(c.video.name).timestamp())
    if rule_name == "url_order":
        return 1 - clip_rule(lambda c: c.video.url)  # the smaller URL wins
    if rule_name == "repeated_clip":
        cue = cues["the clip that does not repeat"]
        return cue.accuracy if cue.decided == len(golds) else 0.5
    return 0.5


def _memory_pass_chance(project) -> float:
    """Chance that a retry answered from the first result page passes: hypergeometric overlap, the rest at 50%."""
    n = gold_pool_ready(project=project, use=GoldPair.Use.QUALIFICATION).count()
    size, need = (
        project.qualification_size,
        math.floor(project.qualification_pass_mark * project.qualification_size) + 1,
    )
    chance = 0.0
    for known in range(size + 1):
        p_known = math.comb(size, known) * math.comb(n - size, size - known) / math.comb(n, size)
        rest = size - known
        p_pass = sum(math.comb(rest, j) for j in range(max(0, need - known), rest + 1)) / 2**rest
        chance += p_known * p_pass
    return chance  # one retry per account (two attempts)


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
    scores = []
    for _ in range(math.ceil(TRIES / attempts)):
        client = AnnotatorClient(demo_site.url, project.pk)
        client.sign_in(*accounts.make(rule.__name__.replace("_", "-")))
        memory = Memory()
        for _ in range(attempts):
            result = _take(client, rule, memory)
            scores.append(result.right)
            assert not result.passed, f"{rule.__name__} passed with {result.right} of {result.total}"
    print(
        f"\n{rule.__name__}: pool accuracy {accuracy:.1%}, expected pass chance per account {chance:.2e} "
        f"(the opposite rule: {inverted:.2e}); {len(scores)} tries, scores {sorted(scores)}"
    )
    assert len(scores) >= TRIES
    assert chance < 0.01 and inverted < 0.01


@pytest.mark.xfail(strict=False, reason="needs A2: retries draw items not seen, items shown on a result page retired")
def test_a_bot_that_remembers_result_pages_fails_its_retries(demo_site, accounts):
    project = demo_site.project
    chance = _memory_pass_chance(project)
    retries = []
    for _ in range(TRIES):
        client = AnnotatorClient(demo_site.url, project.pk)
        client.sign_in(*accounts.make("memory"))
        memory = Memory()
        first = _take(client, remembered, memory)
        assert not first.passed
        retries.append(_take(client, remembered, memory))
    print(
        f"\nremembered result pages: expected pass chance of a retry {chance:.2e}; "
        f"retry scores {sorted(r.right for r in retries)}"
    )
    assert not any(r.passed for r in retries)
    assert chance < 0.01


def test_an_honest_bot_that_watches_and_answers_by_true_return_passes(demo_site, accounts):
    project = demo_site.project
    media = urlparse(settings.MEDIA_URL).path
    by_video = {
        c.video.name: c.segment.true_return
        for c in Clip.objects.filter(segment__project=project).select_related("segment")
    }

    def watch(client, item, k, memory):
        time.sleep(max(0.0, item.duration_s - (time.monotonic() - item.shown_at)))  # both clips play side by side
        left, right = (by_video[urlparse(u).path.removeprefix(media)] for u in (item.left, item.right))
        return "left" if left > right else "right"

    client = AnnotatorClient(demo_site.url, project.pk)
    client.sign_in(*accounts.make("honest"))
    take_url, items = client.start_attempt()
    for item in items:
        item.shown_at = time.monotonic()
        client.answer(item, watch(client, item, 0, Memory()))
    result = client.submit(take_url)
    print(f"\nhonest bot: {result.right} of {result.total}")
    assert result.passed and result.right == result.total


def test_the_demo_pools_pass_their_own_health_check(demo_site):
    project = demo_site.project
    for health in gold_pool_health(project=project):
        print(f"\n{health.label}: {health.size} pairs (needed {health.needed}), most uses of a clip "
              f"{health.max_clip_reuse}; " + ", ".join(f"{c.name} {c.accuracy:.0%} of {c.decided}" for c in health.cues if c.decided))  # fmt: skip
        assert health.ok, health.warnings
        assert health.max_clip_reuse == 1
    qual, honeypot = gold_pool_health(project=project)
    assert qual.size >= 2 * project.qualification_size and honeypot.size >= 10
