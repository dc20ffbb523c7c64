"""Session engine: sessions in the database, each one this process read kept in memory for a few seconds.

Sessions are read on every request. On the annotation hot path that read was the one round trip
left per request besides the lease or submit statement, and on a 2-core box a round trip to another
process costs more than the lookup (docs/adr/0005-three-second-session-and-user-cache.md). So each
web process keeps the sessions it loaded for SESSION_CACHE_SECONDS (the same window as
annotation.access.auth_backends' user rows), and drops one at once when this process saves, cycles
or deletes it. Past the window a session is read from PostgreSQL (one primary-key lookup).

There is no Redis in front any more (this was Django's cached_db engine until issue 16): a request
that needs only PostgreSQL must keep working while Redis is down, and a cache in front of the
database that failed open would bring back, once Redis returned, every session signed out during
the outage (Redis still held it) for the rest of its lifetime. With the process cache in front,
the database read happens at most once per session, process and 3 s, as the Redis read did.

Sessions hold only the login (Clipwise stores nothing else in them), so what the window allows
is narrow: after a logout in one process, the other web processes may accept the
signed-out cookie for up to SESSION_CACHE_SECONDS. A password change is covered the same
way: the session's auth hash is checked against the user row, cached as long. Production
work is not affected even then: the lease and submit statements check the account and the
membership in the database on every request.

    SESSION_ENGINE = "annotation.access.session_store"
"""

from django.contrib.sessions.backends.db import SessionStore as DbStore

from annotation.core.cache import TtlCache

#: How long a process trusts a session it loaded.
SESSION_CACHE_SECONDS = 3.0
#: Sessions kept per process at most (the oldest are dropped first).
SESSION_CACHE_SIZE = 5000

#: This process's copies of sessions, by session key.
SESSIONS = TtlCache(ttl=SESSION_CACHE_SECONDS, size=SESSION_CACHE_SIZE)


class SessionStore(DbStore):
    """Django's db engine, with loads served from process memory for a few seconds."""

    def load(self):
        key = self.session_key
        hit = SESSIONS.get(key) if key else None
        if hit is not None:
            return dict(hit)  # a copy: the request may change its session
        data = super().load()  # a missing or expired session clears self.session_key
        if data and self.session_key:
            SESSIONS.put(self.session_key, dict(data))
        return data

    def save(self, must_create=False):
        session_cache_forget(self.session_key)
        super().save(must_create=must_create)
        session_cache_forget(self.session_key)

    def delete(self, session_key=None):
        session_cache_forget(session_key or self.session_key)
        super().delete(session_key)

    def cycle_key(self):
        session_cache_forget(self.session_key)
        super().cycle_key()


def session_cache_forget(session_key: str | None) -> None:
    """Drop this process's copy of a session (after it is saved, cycled or deleted here)."""
    if session_key:
        SESSIONS.forget(session_key)
