"""The annotator's flows as a browser drives them, over real HTTP: sign in, the test one item at a time, labeling.

The bots of this suite use only what a browser of a signed-in annotator gets: the pages, the JSON the
page scripts fetch (frontend/static/frontend/qualification.js, label.js), the media URLs and their
responses. Every response can be recorded whole (status line, headers, body) for the leak scanner.
When the page flow changes, this is the one place to follow it.
"""

import hashlib
import re
import threading
import time
import uuid
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from urllib.parse import urljoin

import requests

_NEXT_URL = re.compile(r'data-next-url="([^"]+)"')
_ANSWER_URL = re.compile(r'data-answer-url-template="([^"]+)"')
_WRONG = re.compile(
    r'data-wrong-position="(\d+)">\s*<p><strong>Item \d+\.</strong> You answered “([^”]*)”; the answer is “([^”]*)”'
)
_RESULT = re.compile(r'data-result="(passed|failed)"')
_SCORE = re.compile(r"<span data-score>(\d+) of (\d+)</span>")

#: Added to a clip's duration before a bot answers: the server wants 0.9 x duration since it served the item.
WATCH_MARGIN_S = 0.05


class Refused(Exception):
    """The server refused a request: its status and error body {"detail", "code", "field"}."""

    def __init__(self, status: int, body: dict) -> None:
        super().__init__(f"{status} {body}")
        self.status, self.body = status, body


@dataclass
class Recorded:
    """One response as the annotator's browser received it."""

    method: str
    url: str
    status_line: str
    headers: dict[str, str]
    body: bytes
    phase: str
    """What the annotator was doing: "test" (before the result page), "result", "work"."""


class Recorder:
    """Keeps every response of the sessions it is attached to (thread-safe)."""

    def __init__(self) -> None:
        self.responses: list[Recorded] = []
        self.phase = "test"
        self._lock = threading.Lock()

    def attach(self, http: requests.Session) -> None:
        def keep(resp: requests.Response, *args, **kwargs):
            for r in [*resp.history, resp]:
                rec = Recorded(method=r.request.method, url=r.url, status_line=f"HTTP {r.status_code} {r.reason}",
                               headers=dict(r.headers), body=r.content, phase=self.phase)  # fmt: skip
                with self._lock:
                    self.responses.append(rec)
            return resp

        http.hooks["response"].append(keep)


@dataclass
class Media:
    """One side's media URLs (absolute), as the page gets them."""

    video: str
    poster: str


@dataclass
class Item:
    """One served test item: its token, position, both sides' media in screen order, and the clips' length."""

    position: int
    token: str
    left: Media
    right: Media
    duration_s: float
    shown_at: float = field(default_factory=time.monotonic)


@dataclass
class Lease:
    """One leased production pair as label.js gets it."""

    assignment: str
    left: Media
    right: Media
    duration_s: float
    shown_at: float = field(default_factory=time.monotonic)


@dataclass
class Attempt:
    """A started attempt: its test page and the API URLs the page's script uses."""

    take_url: str
    next_url: str
    answer_url_template: str


@dataclass
class Result:
    """What the result page says: passed or not, the score, and the wrong items with the right answer on screen."""

    passed: bool
    right: int
    total: int
    wrong: dict[int, str]  # position -> "left clip better" | "right clip better" | ...


def watch(shown: Item | Lease, extra_s: float = 0.0) -> None:
    """Wait until both clips have played through once since they were shown (the server enforces it)."""
    time.sleep(max(0.0, shown.shown_at + shown.duration_s + WATCH_MARGIN_S + extra_s - time.monotonic()))


class AnnotatorClient:
    """A signed-in annotator's HTTP session against a running site."""

    def __init__(self, base_url: str, project_id: int, recorder: Recorder | None = None) -> None:
        self.base = base_url.rstrip("/") + "/"
        self.project_id = project_id
        self.http = requests.Session()
        self._digests: dict[str, str] = {}
        if recorder is not None:
            recorder.attach(self.http)

    def url(self, path: str) -> str:
        return urljoin(self.base, path.lstrip("/"))

    def _csrf(self) -> str:
        return self.http.cookies.get("csrftoken", "")

    def _post_json(self, path: str, body: dict) -> requests.Response:
        return self.http.post(self.url(path), json=body, headers={"X-CSRFToken": self._csrf(), "Referer": self.base})

    def _media(self, data: dict) -> Media:
        return Media(video=self.url(data["video"]), poster=self.url(data["poster"]))

    def sign_in(self, username: str, password: str) -> None:
        self.http.get(self.url("/accounts/login/")).raise_for_status()
        resp = self.http.post(
            self.url("/accounts/login/"),
            data={"username": username, "password": password, "csrfmiddlewaretoken": self._csrf()},
            headers={"Referer": self.url("/accounts/login/")},
        )
        resp.raise_for_status()
        assert "sessionid" in self.http.cookies, "sign-in failed"

    # The qualification test -------------------------------------------------------------------------------

    def start_attempt(self) -> Attempt:
        """POST the start form; the test page holds no item, only the URLs its script asks."""
        start = self.url(f"/projects/{self.project_id}/qualification/")
        resp = self.http.post(start, data={"csrfmiddlewaretoken": self._csrf()}, headers={"Referer": start})
        resp.raise_for_status()
        next_url, answer_url = _NEXT_URL.search(resp.text), _ANSWER_URL.search(resp.text)
        assert next_url and answer_url, f"no test page at {resp.url}"
        return Attempt(take_url=resp.url, next_url=next_url.group(1), answer_url_template=answer_url.group(1))

    def next_item(self, attempt: Attempt) -> Item | None:
        """Ask for the item to show now, as the page does after Start and after each saved answer; None when done."""
        resp = self._post_json(attempt.next_url, {})
        assert resp.status_code == 200, resp.text
        data = resp.json()
        if data["done"]:
            return None
        item = data["item"]
        return Item(position=item["position"], token=item["token"], left=self._media(item["left"]),
                    right=self._media(item["right"]), duration_s=float(item["duration_s"] or 0))  # fmt: skip

    def answer(self, attempt: Attempt, item: Item, choice: str) -> requests.Response:
        """POST one answer in screen terms, with the decision time the page would report."""
        return self._post_json(
            attempt.answer_url_template.replace("{token}", item.token),
            {"choice": choice, "decision_ms": int(1000 * (time.monotonic() - item.shown_at))},
        )

    def submit(self, attempt: Attempt) -> Result:
        """POST the submit form and read the result page it leads to."""
        take_url = attempt.take_url
        resp = self.http.post(
            take_url.rstrip("/") + "/submit", data={"csrfmiddlewaretoken": self._csrf()}, headers={"Referer": take_url}
        )
        resp.raise_for_status()
        state, score = _RESULT.search(resp.text), _SCORE.search(resp.text)
        assert state and score, f"no result on {resp.url}"
        wrong = {int(pos): right for pos, _, right in _WRONG.findall(resp.text)}
        return Result(passed=state.group(1) == "passed", right=int(score.group(1)), total=int(score.group(2)),
                      wrong=wrong)  # fmt: skip

    # Production work ---------------------------------------------------------------------------------------

    def next_pair(self) -> Lease | None:
        """Lease the next pair (label.js's next-pair call); None when no pair waits (204); Refused otherwise."""
        resp = self._post_json(f"/api/v1/projects/{self.project_id}/next-pair", {})
        if resp.status_code == 204:
            return None
        if resp.status_code != 200:
            raise Refused(resp.status_code, resp.json())
        data = resp.json()
        return Lease(assignment=data["assignment"], left=self._media(data["left"]), right=self._media(data["right"]),
                     duration_s=float(data["duration_s"] or 0))  # fmt: skip

    def judge(self, lease: Lease, choice: str) -> requests.Response:
        """Answer a leased pair as label.js does: a fresh client_id, the decision time since it was shown."""
        return self._post_json(
            "/api/v1/judgements",
            {"assignment": lease.assignment, "choice": choice, "client_id": str(uuid.uuid4()),
             "decision_ms": int(1000 * (time.monotonic() - lease.shown_at))},
        )  # fmt: skip

    # Media -------------------------------------------------------------------------------------------------

    def load(self, shown: Item | Lease) -> None:
        """Fetch both posters and videos, as the player does before it starts."""
        for media in (shown.left, shown.right):
            for url in (media.poster, media.video):
                resp = self.http.get(url)
                assert resp.status_code == 200, f"{url}: {resp.status_code}"
                if url == media.video:
                    self._digests[url] = hashlib.sha256(resp.content).hexdigest()

    def digest(self, url: str) -> str:
        """The SHA-256 of a video's bytes: what identifies a clip once its URLs are opaque."""
        if url not in self._digests:
            resp = self.http.get(url)
            assert resp.status_code == 200, f"{url}: {resp.status_code}"
            self._digests[url] = hashlib.sha256(resp.content).hexdigest()
        return self._digests[url]


def run_threads(fn: Callable, args: Iterable, *, workers: int = 10) -> list:
    """Run fn over args in threads (bots of separate accounts at once), closing each thread's DB connection."""
    from django.db import connections

    def call(arg):
        try:
            return fn(arg)
        finally:
            connections.close_all()

    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(call, args))
