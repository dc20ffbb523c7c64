"""Follow a project's newest usable reward-model bundle, so an agent switches to it without restarting.

    from clipwise_client import Client
    from clipwise_client.follow import BundleFollower
    follower = BundleFollower(Client(), project_id=3, cache_dir="bundles", every_s=120)
    env = LearnedRewardWrapper(gymnasium.make("HalfCheetah-v5"), follower.wait())
    ...
    follower.update(env)   # in the training loop: at most one API call per every_s seconds;
                           # swaps env's bundle when a newer usable run succeeded

``clipwise_client.sb3.BundleFollowerCallback`` calls ``update`` from inside ``model.learn``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from clipwise_client.client import Client, ClipwiseApiError

logger = logging.getLogger(__name__)


class BundleFollower:
    """Polls the API for a project's newest usable bundle and downloads it once into cache_dir.

    Args:
        client: a Client with a read-scope token.
        project_id: whose runs to follow.
        cache_dir: bundles are unpacked into cache_dir/run-<id> (kept, reused across restarts).
        every_s: least seconds between two API calls of ``check``/``update``.
        usable_only: only runs the server marks usable (held-out accuracy above 75%, or no worse
                than the usable run they went on from on the new held-out pairs).
        clock: seconds source (time.monotonic), replaceable for tests.
    """

    def __init__(
        self,
        client: Client,
        project_id: int,
        cache_dir: str | Path,
        *,
        every_s: float = 60.0,
        usable_only: bool = True,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.client = client
        self.project_id = project_id
        self.cache_dir = Path(cache_dir)
        self.every_s = float(every_s)
        self.usable_only = usable_only
        self.clock = clock
        self.current: Path | None = None
        self._last_check: float | None = None

    def check(self, *, force: bool = False) -> Path | None:
        """The directory of a bundle newer than ``current`` when one appeared, else None.

        Asks the server at most once per ``every_s`` (unless force); a refused or failed request
        is logged and answers None, so a training loop never stops on it.
        """
        now = self.clock()
        if not force and self._last_check is not None and now - self._last_check < self.every_s:
            return None
        self._last_check = now
        try:
            path = self.client.latest_bundle(self.project_id, self.cache_dir, usable_only=self.usable_only)
        except (ClipwiseApiError, OSError) as exc:
            logger.warning("could not ask for project %s's newest bundle: %s", self.project_id, exc)
            return None
        if path is None or path == self.current:
            return None
        self.current = path
        return path

    def update(self, *wrappers: Any, force: bool = False) -> bool:
        """Give each wrapper (``set_bundle``) the newer bundle when there is one; True when they changed."""
        path = self.check(force=force)
        if path is None:
            return False
        from clipwise_client.bundle import load_bundle

        bundle = load_bundle(path)  # loaded once, shared by every wrapper
        for wrapper in wrappers:
            wrapper.set_bundle(bundle)
        logger.info("reward bundle switched to %s", bundle.version)
        return True

    def wait(self, *, timeout: float = 3600.0, poll: float = 10.0) -> Path:
        """Block until the project has a usable bundle; its directory."""
        deadline = time.monotonic() + timeout
        while True:
            path = self.check(force=True)
            if path is not None or self.current is not None:
                return path or self.current  # type: ignore[return-value]
            if time.monotonic() > deadline:
                raise TimeoutError(f"project {self.project_id} has no usable bundle after {timeout:.0f} s")
            time.sleep(poll)
