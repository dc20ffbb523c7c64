"""A small, dependency-free client of the Clipwise REST API (urllib from the standard library)."""

from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
import tempfile
import time
import urllib.error
import urllib.parse
import urllib.request
import uuid
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, BinaryIO

#: Statuses after which an export or a run no longer changes.
EXPORT_DONE = ("ready", "failed")
RUN_DONE = ("succeeded", "failed", "cancelled")

Progress = Callable[[dict], None]


#: Redirect statuses a download may answer with (to a presigned URL on the object store).
_REDIRECTS = (301, 302, 303, 307, 308)


class _KeepRedirects(urllib.request.HTTPRedirectHandler):
    """Hand redirects back to the caller instead of following them (with the token) elsewhere."""

    def redirect_request(self, req, fp, code, msg, headers, newurl):  # noqa: ANN001, PLR0913
        return None


_NO_REDIRECTS = urllib.request.build_opener(_KeepRedirects)


class ClipwiseApiError(Exception):
    """A refusal from the server: HTTP status, the error's code, its message and the field at fault.

    ``quota`` is set for code ``quota_exceeded``: {"name", "limit", "requested", "in_use", "unit"}.
    """

    def __init__(
        self, status: int, detail: str, code: str = "error", field: str | None = None, quota: dict | None = None
    ) -> None:
        super().__init__(f"{status} {code}: {detail}")
        self.status = status
        self.detail = detail
        self.code = code
        self.field = field
        self.quota = quota


def trajectory_npz(*, qpos, qvel, observations, actions, rewards=None, successes=None) -> bytes:
    """Pack a trajectory's arrays as the .npz the upload endpoint expects (qpos[t]/qvel[t]: state of observation t)."""
    import numpy as np

    arrays = {"qpos": qpos, "qvel": qvel, "observations": observations, "actions": actions}
    if rewards is not None:
        arrays["rewards"] = rewards
    if successes is not None:
        arrays["successes"] = successes
    buf = io.BytesIO()
    np.savez_compressed(buf, **{k: np.asarray(v) for k, v in arrays.items()})
    return buf.getvalue()


class Client:
    """The Clipwise API as Python methods; every call sends the API token and raises ClipwiseApiError on a refusal.

    Args:
        base_url: the server, e.g. "https://clipwise.example" (default: $CLIPWISE_URL).
        token: an API token from the API tokens page (default: $CLIPWISE_TOKEN).
        timeout: seconds per HTTP request.
        max_retries: how often a 429 (throttled, or the project's render queue full) is retried after its
            Retry-After.
    """

    def __init__(
        self, base_url: str | None = None, token: str | None = None, *, timeout: float = 60.0, max_retries: int = 5
    ):
        base_url = base_url or os.environ.get("CLIPWISE_URL")
        token = token or os.environ.get("CLIPWISE_TOKEN")
        if not base_url:
            raise ValueError("No server: pass base_url or set CLIPWISE_URL (e.g. http://127.0.0.1:8000).")
        if not token:
            raise ValueError(
                "No API token: pass token or set CLIPWISE_TOKEN (create one on the server's API tokens page)."
            )
        self.base_url = base_url.rstrip("/")
        self.token = token
        self.timeout = timeout
        self.max_retries = max_retries

    # --- HTTP ---------------------------------------------------------------------------

    def _url(self, path: str, params: dict | None = None) -> str:
        url = path if path.startswith("http") else f"{self.base_url}/api/v1/{path.lstrip('/')}"
        if params:
            clean = {k: (str(v).lower() if isinstance(v, bool) else v) for k, v in params.items() if v is not None}
            url += ("&" if "?" in url else "?") + urllib.parse.urlencode(clean)
        return url

    def _open(
        self,
        method: str,
        url: str,
        *,
        body: bytes | None = None,
        content_type: str | None = None,
        follow_redirects: bool = True,
    ):
        headers = {
            "Authorization": f"Token {self.token}",
            "Accept": "application/json",
            "User-Agent": "clipwise-client/0.1",
        }
        if content_type:
            headers["Content-Type"] = content_type
        for attempt in range(self.max_retries + 1):
            request = urllib.request.Request(url, data=body, method=method, headers=headers)
            try:
                if not follow_redirects:
                    return _NO_REDIRECTS.open(request, timeout=self.timeout)
                return urllib.request.urlopen(request, timeout=self.timeout)  # noqa: S310 (the URL is the configured server)
            except urllib.error.HTTPError as exc:
                if not follow_redirects and exc.code in _REDIRECTS:
                    return exc  # the caller follows it (an HTTPError is a response: headers, read())
                if exc.code == 429 and attempt < self.max_retries:
                    time.sleep(float(exc.headers.get("Retry-After") or 1))
                    continue
                raise _api_error(exc) from None
        raise AssertionError("unreachable")

    def request(self, method: str, path: str, *, params: dict | None = None, json_body: Any = None) -> Any:
        """One JSON request; returns the decoded body (None for an empty one)."""
        body = None if json_body is None else json.dumps(json_body).encode()
        with self._open(
            method, self._url(path, params), body=body, content_type="application/json" if body else None
        ) as resp:
            data = resp.read()
        return json.loads(data) if data else None

    def paginate(self, path: str, params: dict | None = None, *, page_size: int = 500) -> Iterator[dict]:
        """Every item of a list endpoint, following its pages."""
        url: str | None = self._url(path, {**(params or {}), "limit": page_size})
        while url:
            page = self.request("GET", url)
            yield from page["results"]
            url = page["next"]

    def _download(self, path: str, dest: BinaryIO) -> tuple[str, str | None]:
        """Stream a file endpoint into dest; returns (sha256 of what came, the server's X-Checksum-SHA256).

        A server on object storage answers with a redirect to a short-lived presigned URL: the
        checksum rides on the redirect, and the file is fetched from the URL without the API token
        (the object store must never see it, and refuses a request with two kinds of credentials).
        """
        digest = hashlib.sha256()
        with self._open("GET", self._url(path), follow_redirects=False) as first:
            expected = first.headers.get("X-Checksum-SHA256")
            if first.status in _REDIRECTS:
                location = urllib.parse.urljoin(first.url, first.headers["Location"])
                request = urllib.request.Request(location, headers={"User-Agent": "clipwise-client/0.1"})
                try:
                    resp = urllib.request.urlopen(request, timeout=self.timeout)  # noqa: S310 (where the server sent us)
                except urllib.error.HTTPError as exc:
                    raise ClipwiseApiError(exc.code, f"the file's download URL answered {exc.code}", code="download")
            else:
                resp = first
            with resp:
                while chunk := resp.read(1 << 20):
                    dest.write(chunk)
                    digest.update(chunk)
        return digest.hexdigest(), expected

    # --- projects, trajectories, segments -------------------------------------------------

    def projects(self) -> list[dict]:
        """Every project with its sizes and environment spec."""
        return list(self.paginate("projects"))

    def project(self, project_id: int) -> dict:
        """One project, with ``spec`` (nq, nv, obs_dim, act_dim, dt, segment_steps)."""
        return self.request("GET", f"projects/{project_id}")

    def upload_trajectory(
        self,
        project_id: int,
        data: bytes | str | Path | BinaryIO,
        *,
        source: str = "policy",
        policy_name: str = "",
        training_step: int | None = None,
        metadata: dict | None = None,
        filename: str = "trajectory.npz",
    ) -> dict:
        """Upload one trajectory .npz (bytes, a path or a binary file); returns its id, segments and clip status."""
        if isinstance(data, (str, Path)):
            filename = Path(data).name
            data = Path(data).read_bytes()
        elif not isinstance(data, (bytes, bytearray)):
            data = data.read()
        fields = {"source": source, "policy_name": policy_name}
        if training_step is not None:
            fields["training_step"] = str(training_step)
        if metadata is not None:
            fields["metadata"] = json.dumps(metadata)
        body, content_type = _multipart(fields, {"file": (filename, bytes(data))})
        with self._open(
            "POST", self._url(f"projects/{project_id}/trajectories"), body=body, content_type=content_type
        ) as resp:
            return json.loads(resp.read())

    def trajectory(self, trajectory_id: int) -> dict:
        """A trajectory's segments and its clips' render status."""
        return self.request("GET", f"trajectories/{trajectory_id}")

    def wait_trajectory(
        self, trajectory_id: int, *, timeout: float = 600, poll: float = 2.0, progress: Progress | None = None
    ) -> dict:
        """Poll until the trajectory's clips are no longer rendering (status ready or failed)."""
        return self._wait(
            lambda: self.trajectory(trajectory_id), lambda t: t["status"] != "rendering", timeout, poll, progress
        )

    def segments(
        self, project_id: int, *, trajectory: int | None = None, clip_status: str | None = None
    ) -> Iterator[dict]:
        """A project's segments with clip status and media URLs."""
        return self.paginate(f"projects/{project_id}/segments", {"trajectory": trajectory, "clip_status": clip_status})

    def segment(self, segment_id: int) -> dict:
        """One segment with its clip."""
        return self.request("GET", f"segments/{segment_id}")

    # --- labels ---------------------------------------------------------------------------

    def pairs(self, project_id: int, *, state: str | None = None, kind: str | None = None) -> Iterator[dict]:
        """A project's pairs (gold pairs never)."""
        return self.paginate(f"projects/{project_id}/pairs", {"state": state, "kind": kind})

    def judgements(
        self, project_id: int, *, pair: int | None = None, created_after: str | None = None
    ) -> Iterator[dict]:
        """Individual votes, annotators pseudonymised per project."""
        return self.paginate(f"projects/{project_id}/judgements", {"pair": pair, "created_after": created_after})

    def preferences(self, project_id: int, **filters) -> Iterator[dict]:
        """Aggregated preferences, with the export filters (agreement, include_equal, min_annotator_quality, voters …)."""
        return self.paginate(f"projects/{project_id}/preferences", filters)

    def next_queries(self, project_id: int, n: int = 50) -> list[dict]:
        """The next n pairs annotators will be served (highest active-selection priority first)."""
        return self.request("GET", f"projects/{project_id}/queries/next", params={"limit": n})["results"]

    # --- dataset exports ------------------------------------------------------------------

    def export_start(self, project_id: int, *, format: str = "jsonl", **filters) -> dict:  # noqa: A002 (the API's name)
        """Start a new dataset version; returns the export (status pending)."""
        return self.request("POST", f"projects/{project_id}/exports/start", json_body={"format": format, **filters})

    def export(self, export_id: int) -> dict:
        """An export's status, progress, counts and checksum."""
        return self.request("GET", f"exports/{export_id}")

    def exports(self, project_id: int) -> list[dict]:
        """A project's exports, newest first."""
        return list(self.paginate(f"projects/{project_id}/exports"))

    def wait_export(
        self, export_id: int, *, timeout: float = 3600, poll: float = 1.0, progress: Progress | None = None
    ) -> dict:
        """Poll until the export is ready; raises ClipwiseApiError if it failed."""
        export = self._wait(
            lambda: self.export(export_id), lambda e: e["status"] in EXPORT_DONE, timeout, poll, progress
        )
        if export["status"] == "failed":
            raise ClipwiseApiError(500, f"export {export_id} failed: {export['error']}", code="export_failed")
        return export

    def download_export(self, export_id: int, path: str | Path) -> Path:
        """Stream a ready export's zip to path, checking its sha256 against the server's."""
        path = Path(path)
        tmp = path.with_name(path.name + ".part")
        with open(tmp, "wb") as fh:
            got, expected = self._download(f"exports/{export_id}/download", fh)
        if expected and got != expected:
            tmp.unlink()
            raise ClipwiseApiError(
                502, f"checksum mismatch for export {export_id}: got {got}, expected {expected}", code="checksum"
            )
        tmp.replace(path)
        return path

    def export_dataset(
        self, project_id: int, path: str | Path, *, format: str = "jsonl", progress: Progress | None = None, **filters
    ) -> Path:  # noqa: A002
        """Start an export, wait for it and download it to path: the one call most scripts need."""
        export = self.export_start(project_id, format=format, **filters)
        self.wait_export(export["id"], progress=progress)
        return self.download_export(export["id"], path)

    # --- reward-model runs ----------------------------------------------------------------

    def run_start(self, project_id: int, **params) -> dict:
        """Start a reward-model training run (write scope); params as in the API (architecture, ensemble_size …)."""
        return self.request("POST", f"projects/{project_id}/runs/start", json_body=params)

    def run(self, run_id: int) -> dict:
        """A run's status, progress and per-epoch metrics."""
        return self.request("GET", f"runs/{run_id}")

    def runs(self, project_id: int) -> list[dict]:
        """A project's runs, newest first."""
        return list(self.paginate(f"projects/{project_id}/runs"))

    def run_cancel(self, run_id: int) -> dict:
        """Ask a run to stop (write scope)."""
        return self.request("POST", f"runs/{run_id}/cancel")

    def wait_run(
        self, run_id: int, *, timeout: float = 4 * 3600, poll: float = 2.0, progress: Progress | None = None
    ) -> dict:
        """Poll until the run succeeded, failed or was cancelled; returns the final run."""
        return self._wait(lambda: self.run(run_id), lambda r: r["status"] in RUN_DONE, timeout, poll, progress)

    def download_bundle(self, run_id: int, directory: str | Path) -> Path:
        """Download a finished run's bundle and unpack it into directory (load it with clipwise_client.bundle.load_bundle)."""
        directory = Path(directory)
        with tempfile.TemporaryFile() as tmp:
            got, expected = self._download(f"runs/{run_id}/bundle", tmp)
            if expected and got != expected:
                raise ClipwiseApiError(502, f"checksum mismatch for the bundle of run {run_id}", code="checksum")
            tmp.seek(0)
            with zipfile.ZipFile(tmp) as zf:
                _safe_extract(zf, directory)
        return directory

    def latest_bundle(self, project_id: int, cache_dir: str | Path, *, usable_only: bool = True) -> Path | None:
        """The newest succeeded (and, by default, usable) run's bundle, unpacked into cache_dir/run-<id>.

        Lists the project's runs, picks the most recently finished one that succeeded with a
        bundle, downloads and unpacks it once (an existing cache_dir/run-<id> is reused) and
        returns its directory; None when the project has no such run yet.
        """
        runs = [
            r
            for r in self.runs(project_id)
            if r["status"] == "succeeded" and r.get("bundle") and (r.get("usable") or not usable_only)
        ]
        if not runs:
            return None
        newest = max(runs, key=lambda r: (r.get("finished_at") or "", r["id"]))
        target = Path(cache_dir) / f"run-{newest['id']}"
        if (target / "config.json").is_file():
            return target
        partial = target.with_name(target.name + f".part-{uuid.uuid4().hex[:8]}")
        try:
            self.download_bundle(newest["id"], partial)
            partial.replace(target)  # whole or not at all: a reader never sees half a bundle
        finally:
            if partial.exists():
                shutil.rmtree(partial, ignore_errors=True)
        return target

    # --- helpers --------------------------------------------------------------------------

    @staticmethod
    def _wait(fetch, done, timeout: float, poll: float, progress: Progress | None) -> dict:
        deadline = time.monotonic() + timeout
        while True:
            state = fetch()
            if progress:
                progress(state)
            if done(state):
                return state
            if time.monotonic() > deadline:
                raise TimeoutError(f"still {state.get('status')} after {timeout:.0f} s")
            time.sleep(poll)


def _api_error(exc: urllib.error.HTTPError) -> ClipwiseApiError:
    try:
        body = json.loads(exc.read() or b"{}")
    except ValueError:
        body = {}
    if not isinstance(body, dict):
        body = {}
    quota = body.get("quota")
    return ClipwiseApiError(
        exc.code,
        str(body.get("detail") or exc.reason),
        str(body.get("code") or "error"),
        body.get("field"),
        quota if isinstance(quota, dict) else None,
    )


def _multipart(fields: dict[str, str], files: dict[str, tuple[str, bytes]]) -> tuple[bytes, str]:
    boundary = f"clipwise-{uuid.uuid4().hex}"
    out = io.BytesIO()
    for name, value in fields.items():
        out.write(f'--{boundary}\r\nContent-Disposition: form-data; name="{name}"\r\n\r\n'.encode())
        out.write(str(value).encode() + b"\r\n")
    for name, (filename, payload) in files.items():
        out.write(
            f'--{boundary}\r\nContent-Disposition: form-data; name="{name}"; filename="{filename}"\r\n'
            "Content-Type: application/octet-stream\r\n\r\n".encode()
        )
        out.write(payload + b"\r\n")
    out.write(f"--{boundary}--\r\n".encode())
    return out.getvalue(), f"multipart/form-data; boundary={boundary}"


def _safe_extract(zf: zipfile.ZipFile, directory: Path) -> None:
    """Unpack into directory (dropping one top-level folder all members share), never outside it."""
    directory.mkdir(parents=True, exist_ok=True)
    root = directory.resolve()
    names = [m.filename for m in zf.infolist() if not m.is_dir()]
    tops = {n.split("/", 1)[0] for n in names}
    strip = len(tops) == 1 and all("/" in n for n in names)
    for member in zf.infolist():
        if member.is_dir():
            continue
        name = member.filename.split("/", 1)[1] if strip else member.filename
        target = (root / name).resolve()
        if not target.is_relative_to(root):
            raise ClipwiseApiError(502, f"unsafe path in bundle: {member.filename}", code="unsafe_bundle")
        target.parent.mkdir(parents=True, exist_ok=True)
        with zf.open(member) as src, open(target, "wb") as dst:
            shutil.copyfileobj(src, dst)
