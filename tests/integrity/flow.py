"""The qualification test as a browser drives it, over real HTTP: sign in, start, read the items, answer, submit.

The bots of this suite use only what a browser of a signed-in annotator gets: the pages, the JSON in
them, the media URLs and their responses. When the page flow changes (one item at a time), this is
the one place to follow it.
"""

import json
import re
import time
from dataclasses import dataclass, field
from urllib.parse import urljoin

import requests

_ITEMS = re.compile(r'<script id="qualification-items" type="application/json">(.*?)</script>', re.S)
_WRONG = re.compile(
    r'data-wrong-position="(\d+)">\s*<p><strong>Item \d+\.</strong> You answered “([^”]*)”; the answer is “([^”]*)”'
)
_RESULT = re.compile(r'data-result="(passed|failed)"')
_SCORE = re.compile(r"<span data-score>(\d+) of (\d+)</span>")


@dataclass
class Item:
    """One test item as the page gives it: a token and the two clips' URLs in screen order."""

    position: int
    token: str
    left: str
    right: str
    duration_s: float
    shown_at: float = field(default_factory=time.monotonic)


@dataclass
class Result:
    """What the result page says: passed or not, the score, and the wrong items with the right answer on screen."""

    passed: bool
    right: int
    total: int
    wrong: dict[int, str]  # position -> "left clip better" | "right clip better" | ...


class AnnotatorClient:
    """A signed-in annotator's HTTP session against a running site."""

    def __init__(self, base_url: str, project_id: int) -> None:
        self.base = base_url.rstrip("/") + "/"
        self.project_id = project_id
        self.http = requests.Session()

    def url(self, path: str) -> str:
        return urljoin(self.base, path.lstrip("/"))

    def _csrf(self) -> str:
        return self.http.cookies.get("csrftoken", "")

    def sign_in(self, username: str, password: str) -> None:
        self.http.get(self.url("/accounts/login/")).raise_for_status()
        resp = self.http.post(
            self.url("/accounts/login/"),
            data={"username": username, "password": password, "csrfmiddlewaretoken": self._csrf()},
            headers={"Referer": self.url("/accounts/login/")},
        )
        resp.raise_for_status()
        assert "sessionid" in self.http.cookies, "sign-in failed"

    def start_attempt(self) -> tuple[str, list[Item]]:
        """POST the start form; returns the test page's URL and its items."""
        start = self.url(f"/projects/{self.project_id}/qualification/")
        resp = self.http.post(start, data={"csrfmiddlewaretoken": self._csrf()}, headers={"Referer": start})
        resp.raise_for_status()
        found = _ITEMS.search(resp.text)
        assert found, f"no test items on {resp.url}"
        items = [
            Item(position=i["position"], token=i["token"], left=self.url(i["left"]["video"]),
                 right=self.url(i["right"]["video"]), duration_s=float(i["duration_s"] or 0))
            for i in json.loads(found.group(1))
        ]  # fmt: skip
        return resp.url, items

    def answer(self, item: Item, choice: str) -> None:
        """POST one answer in screen terms, as qualification.js does."""
        resp = self.http.post(
            self.url(f"/api/v1/qualification/items/{item.token}/answer"),
            json={"choice": choice, "decision_ms": int(1000 * (time.monotonic() - item.shown_at))},
            headers={"X-CSRFToken": self._csrf(), "Referer": self.base},
        )
        assert resp.status_code == 200, resp.text

    def submit(self, take_url: str) -> Result:
        """POST the submit form and read the result page."""
        resp = self.http.post(
            take_url.rstrip("/") + "/submit", data={"csrfmiddlewaretoken": self._csrf()}, headers={"Referer": take_url}
        )
        resp.raise_for_status()
        state, score = _RESULT.search(resp.text), _SCORE.search(resp.text)
        assert state and score, f"no result on {resp.url}"
        wrong = {int(pos): right for pos, _, right in _WRONG.findall(resp.text)}
        return Result(passed=state.group(1) == "passed", right=int(score.group(1)), total=int(score.group(2)),
                      wrong=wrong)  # fmt: skip
