"""The leak scanner: every byte the annotator's browser gets, during a full test and 50 production answers.

An honest annotator (tests/integrity/test_bots.py's honest bot, watching every clip) takes the test
and then answers 50 production pairs, honeypots among them, over real HTTP; every response (status
line, headers, body: pages, the scripts they load, JSON, posters, videos) is recorded. Then: nothing
served names a gold or honeypot pair, a segment or a clip, their answers or true returns, or a stored
file; no answer is served before the result page; and "take the larger file" is at chance on the
served gold and honeypot pairs.
"""

import json
import math
import re
from collections import Counter
from urllib.parse import urljoin, urlparse

import pytest

from annotation.models import Assignment, Clip, Membership, Segment
from qualification.models import GoldPair, Honeypot, QualificationItem

from .flow import AnnotatorClient, Lease, Recorder, watch
from .test_bots import honest_item_choice, honest_pair_choice

pytestmark = [pytest.mark.slow, pytest.mark.worker, pytest.mark.django_db]

PRODUCTION_ANSWERS = 50
_SCRIPT = re.compile(r'<script[^>]+src="([^"]+)"|<link[^>]+href="([^"]+\.css)"')
_IMPORT = re.compile(r'from\s+"(\./[^"]+\.js)"')
#: Words that name what the annotator must not know (whole words: "corrections" in the player is fine).
_WORDS = re.compile(rb"(?i)\b(gold|honeypots?|correct|true_return|true return)\b")
#: A number in an identifier's context: "pair 12", "segment_id": 12, "clip-12", "gold=12".
_ID_CONTEXT = re.compile(rb"(?i)\b(?:pair|gold|segment|clip|honeypot|trajectory)s?(?:[_ -]?id)?[\"' :=/_-]{1,3}(\d+)")
#: JSON keys the annotator's pages may get; anything else is a new field to look at before it ships.
_JSON_KEYS = {"done", "answered", "total", "item", "token", "position", "left", "right", "video", "poster", "fps",
              "duration_s", "assignment", "expires_at", "n_frames", "status", "answered_today", "open"}  # fmt: skip


def _is_text(rec) -> bool:
    kind = rec.headers.get("Content-Type", "")
    return kind.startswith(("text/", "application/json", "application/javascript"))


def _fetch_assets(client: AnnotatorClient, page_url: str, html: str) -> None:
    """GET the scripts and styles a page loads, and the ES modules they import, as the browser does."""
    todo = [urljoin(page_url, a or b) for a, b in _SCRIPT.findall(html)]
    done = set()
    while todo:
        url = todo.pop()
        if url in done or urlparse(url).netloc != urlparse(page_url).netloc:
            continue
        done.add(url)
        resp = client.http.get(url)
        assert resp.status_code == 200, url
        if url.endswith(".js"):
            todo += [urljoin(url, m) for m in _IMPORT.findall(resp.text)]


def _keys(value):
    """Every key of a JSON value, nested ones included."""
    if isinstance(value, dict):
        for k, v in value.items():
            yield k
            yield from _keys(v)
    elif isinstance(value, list):
        for v in value:
            yield from _keys(v)


def _wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson 95% interval of a rate k / n."""
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return centre - half, centre + half


def test_nothing_served_during_a_test_and_50_answers_identifies_gold_or_honeypots_and_file_size_is_at_chance(
    demo_site, accounts
):
    project = demo_site.project
    recorder = Recorder()
    client = AnnotatorClient(demo_site.url, project.pk, recorder)
    username, password = accounts.make()
    client.sign_in(username, password)

    # The test, as the browser goes through it.
    work_page = client.http.get(client.url(f"/projects/{project.pk}/"))
    _fetch_assets(client, work_page.url, work_page.text)
    attempt = client.start_attempt()
    take = client.http.get(attempt.take_url)
    _fetch_assets(client, take.url, take.text)
    served = []  # ("item" | "lease", token, left video url, right video url)
    while (item := client.next_item(attempt)) is not None:
        client.load(item)
        assert client.answer(attempt, item, honest_item_choice(item)).status_code == 200
        served.append(("item", item.token, item.left.video, item.right.video))
    recorder.phase = "result"
    result = client.submit(attempt)
    assert result.passed

    # Production work: the label page, its scripts and counts, 50 answers.
    recorder.phase = "work"
    label = client.http.get(client.url(f"/projects/{project.pk}/label/"))
    assert label.status_code == 200
    _fetch_assets(client, label.url, label.text)
    progress = re.search(r'data-progress-url="([^"]+)"', label.text)
    for _ in range(PRODUCTION_ANSWERS):
        lease: Lease | None = client.next_pair()
        assert lease is not None, "the demo ran out of pairs"
        client.load(lease)
        choice = honest_pair_choice(lease)
        watch(lease, max(0.0, project.min_decision_ms / 1000 + 0.1 - lease.duration_s))
        assert client.judge(lease, choice).status_code == 201
        served.append(("lease", lease.assignment, lease.left.video, lease.right.video))
        if progress and len(served) % 10 == 0:
            client.http.get(client.url(progress.group(1)))
    membership = Membership.objects.get(project=project, user__username=username)
    assert membership.status == Membership.Status.ACTIVE

    # What must not be known.
    golds = list(GoldPair.objects.filter(pair__project=project).select_related("pair"))
    honeypots = list(Honeypot.objects.filter(pair__project=project).select_related("gold"))
    secret_ids = {g.pk for g in golds} | {g.pair_id for g in golds} | {h.pair_id for h in honeypots}
    segments = list(Segment.objects.filter(project=project))
    secret_ids |= {s.pk for s in segments} | set(
        Clip.objects.filter(segment__project=project).values_list("pk", flat=True)
    )
    returns = {f"{s.true_return:.{d}f}".encode() for s in segments if s.true_return and abs(s.true_return) >= 1
               for d in (2, 3, 4)}  # fmt: skip
    names = set()
    for clip in Clip.objects.filter(segment__project=project):
        for f in (clip.video, clip.poster):
            if f:
                names |= {f.name.encode(), f.name.rsplit("/", 1)[-1].encode()}
    explanations = {g.explanation.encode() for g in golds}

    texts = [r for r in recorder.responses if _is_text(r)]
    problems = []
    json_keys = set()
    for rec in recorder.responses:
        head = (rec.status_line + "\n" + "\n".join(f"{k}: {v}" for k, v in rec.headers.items())).encode()
        blob = head + b"\n" + rec.body
        where = f"{rec.method} {urlparse(rec.url).path} ({rec.phase})"
        for name in names:
            if name in blob:
                problems.append(f"{where}: stored file name {name!r}")
        if b"clips/" in blob or b"/media/" in blob:
            problems.append(f"{where}: a stored media path")
        if rec in texts or rec.body[:1] in (b"{", b"<"):
            for m in _WORDS.finditer(blob):
                if rec.phase != "result":  # the result page explains the wrong items: that is its job
                    problems.append(f"{where}: the word {m.group(0)!r}")
            for m in _ID_CONTEXT.finditer(blob):
                if int(m.group(1)) in secret_ids:
                    problems.append(f"{where}: an id in {m.group(0)!r}")
            for value in returns:
                if re.search(rb"(?<![\d.])" + re.escape(value) + rb"(?!\d)", blob):
                    problems.append(f"{where}: a true return {value!r}")
            if rec.phase != "result":
                for text in explanations:
                    if text in blob:
                        problems.append(f"{where}: a gold explanation (an answer) before the result page")
                for label_text in (b"left clip better", b"right clip better", b"data-wrong-position"):
                    if label_text in blob:
                        problems.append(f"{where}: {label_text!r} before the result page")
        if rec.headers.get("Content-Type", "").startswith("application/json") and rec.body:
            json_keys |= set(_keys(json.loads(rec.body)))
    media = [r for r in recorder.responses if "/m/" in r.url]
    header_sets = {tuple(sorted(k for k in r.headers if k not in ("Date",))) for r in media if r.method == "GET"}
    kinds = Counter(r.headers.get("Content-Type", "?") for r in recorder.responses)
    print(
        f"\nrecorded {len(recorder.responses)} responses, {sum(len(r.body) for r in recorder.responses)} bytes: "
        f"{dict(kinds)}; JSON keys {sorted(json_keys)}; media header sets {header_sets}"
    )
    assert not problems, "\n".join(problems[:40])
    assert json_keys <= _JSON_KEYS, f"new JSON fields served to annotators: {sorted(json_keys - _JSON_KEYS)}"
    assert not any(h in ("ETag", "Last-Modified") for hs in header_sets for h in hs)

    # "Take the larger file" on the served gold and honeypot pairs.
    size = {r.url: int(r.headers.get("Content-Length", len(r.body))) for r in media if r.method == "GET"}
    honeypot_gold = {h.pair_id: h.gold for h in honeypots}
    right = n = ties = 0
    for kind, token, left, right_url in served:
        if kind == "item":
            row = QualificationItem.objects.select_related("gold").get(token=token)
            gold, left_is_a = row.gold, row.left_is_a
        else:
            a = Assignment.objects.get(token=token)
            gold, left_is_a = honeypot_gold.get(a.pair_id), a.left_is_a
            if gold is None:
                continue
        if gold.correct not in ("a", "b"):
            continue
        correct_side = "left" if (gold.correct == "a") == left_is_a else "right"
        ties += size[left] == size[right_url]
        pick = "right" if size[right_url] > size[left] else "left"  # the larger_file bot: left on a tie
        right += pick == correct_side
        n += 1
    low, high = _wilson(right, n)
    print(
        f"larger file on {n} served gold and honeypot pairs ({sum(k == 'lease' for k, *_ in served)} leases): "
        f"right {right} of {n} = {right / n:.1%}, 95% interval [{low:.1%}, {high:.1%}]; {ties} of {n} sizes equal; "
        f"distinct video sizes served {sorted(set(size.values()))}"
    )
    # Honeypots from the first answers on: the first within 10, then gaps of at most 2 / 0.2 - 2 = 8 pairs, so at
    # least 5 among 50 answers (10 expected).
    assert n - project.qualification_size >= 5
    # The rule is at chance by construction when both clips of every served pair have one size: its hit rate
    # (printed above with its interval) then only measures the random left/right order, and asserting that
    # interval would fail by chance in one run in twenty.
    assert ties == n, f"the two clips of {n - ties} of {n} served gold and honeypot pairs differ in size"
