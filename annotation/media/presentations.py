"""Per-presentation media URLs: opaque, signed, bound to one user, one lease or test item, one side and one file.

An annotator never sees a clip's stored name or id. Each presentation (a lease's two clips, a
qualification item's two clips) gets its own URLs, ``/m/<token>``, where the token carries only: the holder kind
(``l`` lease, ``q`` test item), the holder's own token (a UUID the page already has), the screen
side, the file (video or poster), the user id and an expiry, signed with an HMAC-SHA256 whose key
is derived once per process from SECRET_KEY and ``MEDIA_SALT`` (django.utils.crypto.salted_hmac's
derivation). django.core.signing.dumps would do the same, re-deriving the key and going through
JSON each time: about 50 us for a lease's four URLs against about 13 us for this form (best of
five runs on the 2-core dev box). The same clip shown twice (a gold pair and its honeypot, or
two annotators) gets unrelated URLs, and a honeypot's URLs look exactly like a production pair's.

The view (frontend.views.checked_media) reads the token, checks the signed-in user, and asks the
holder's owner whether the presentation is still live: ``lease_media_name`` below for leases,
qualification.selectors for test items. Only then is the file sent.
"""

import base64
import hashlib
import hmac
import uuid
from dataclasses import dataclass
from datetime import datetime
from functools import lru_cache

from django.conf import settings
from django.db import connection
from django.urls import reverse
from django.utils import timezone

from annotation.models import Assignment, Membership

#: Salt of the media tokens: a token signed for anything else never opens a file.
MEDIA_SALT = "clipwise.media.presentation"
#: Holder kinds.
LEASE, ITEM = "l", "q"
#: Files a presentation may send, by their one-letter name in a token.
FILES = {"v": "video", "p": "poster"}
#: Screen sides.
SIDES = ("l", "r")


@dataclass(frozen=True)
class MediaGrant:
    """What a valid token allows: this user may fetch this file of this side of this holder until expires."""

    kind: str
    holder: str
    side: str
    file: str
    user_id: int
    expires: int


@lru_cache(maxsize=1)
def _key() -> bytes:
    """The HMAC key of media tokens, derived from SECRET_KEY and the salt as salted_hmac derives its keys."""
    return hashlib.sha256((MEDIA_SALT + settings.SECRET_KEY).encode()).digest()


def _sign(payload: str) -> str:
    mac = hmac.new(_key(), payload.encode(), hashlib.sha256).digest()[:18]
    return base64.urlsafe_b64encode(mac).decode()


def media_url(*, kind: str, holder, side: str, file: str, user_id: int, expires_at: datetime) -> str:
    """The opaque URL of one file of one side of a presentation."""
    holder_hex = holder.hex if isinstance(holder, uuid.UUID) else str(holder).replace("-", "")
    payload = f"{kind}{side}{file}.{holder_hex}.{int(user_id)}.{int(expires_at.timestamp())}"
    return f"{_url_prefix()}{payload}.{_sign(payload)}"


@lru_cache(maxsize=1)
def _url_prefix() -> str:
    """The media view's URL without its token (reversed once: the lease path makes four URLs a pair)."""
    return reverse("presented-media", args=["t"])[:-1]


def presentation_urls(*, kind: str, holder, user_id: int, expires_at: datetime) -> dict[str, dict[str, str]]:
    """Both sides' video and poster URLs, as {"left": {"video", "poster"}, "right": {...}}."""
    out = {}
    for side, name in (("l", "left"), ("r", "right")):
        out[name] = {
            FILES[f]: media_url(kind=kind, holder=holder, side=side, file=f, user_id=user_id, expires_at=expires_at)
            for f in ("v", "p")
        }
    return out


def media_grant_read(token: str) -> MediaGrant | None:
    """The grant a token carries, or None when it is forged, malformed or past its expiry."""
    payload, _, mac = token.rpartition(".")
    if not payload or not hmac.compare_digest(mac.encode(), _sign(payload).encode()):
        return None
    try:
        head, holder, user_id, expires = payload.split(".")
        kind, side, file = head
        grant = MediaGrant(
            kind=kind,
            holder=uuid.UUID(hex=holder).hex,
            side=side,
            file=file,
            user_id=int(user_id),
            expires=int(expires),
        )
    except ValueError:
        return None
    if grant.kind not in (LEASE, ITEM) or grant.side not in SIDES or grant.file not in FILES:
        return None
    if grant.expires < timezone.now().timestamp():
        return None
    return grant


def side_file_name(*, left_is_a: bool, side: str, names: dict[str, str]) -> str:
    """The stored name of one side's file, from the A and B names {"a": ..., "b": ...}."""
    return names["a"] if (side == "l") == left_is_a else names["b"]


#: The one clip a lease's grant opens, in one round trip: the lease is the user's, live, and its project
#: still admits them; the clip is the side's (A or B as the lease put them on the screen). Raw SQL
#: because this runs twice a labelled pair: the ORM's four-join query cost about 1.5 ms of Python to
#: build each time, a quarter of the web's CPU per pair (bench/RESULTS.md#annotate_load).
_LEASE_CLIP_SQL = """
SELECT c.video, c.poster
  FROM annotation_assignment a
  JOIN annotation_pair p ON p.id = a.pair_id
  JOIN annotation_membership m ON m.project_id = p.project_id AND m.user_id = a.annotator_id AND m.status = %s
  JOIN annotation_clip c ON c.segment_id = CASE WHEN a.left_is_a = %s THEN p.segment_a_id ELSE p.segment_b_id END
 WHERE a.token = %s AND a.annotator_id = %s AND a.state = %s AND a.expires_at > %s
"""


def lease_media_name(*, grant: MediaGrant, user) -> str | None:
    """The stored name the grant opens, if its lease is the user's, live, and they may still work on the project."""
    token = Assignment._meta.get_field("token").get_db_prep_value(uuid.UUID(hex=grant.holder), connection)
    now = connection.ops.adapt_datetimefield_value(timezone.now())
    with connection.cursor() as cur:
        cur.execute(
            _LEASE_CLIP_SQL,
            [Membership.Status.ACTIVE.value, grant.side == "l", token, user.pk, Assignment.State.LIVE.value, now],
        )
        row = cur.fetchone()
    if row is None:
        return None
    video, poster = row
    return (video if FILES[grant.file] == "video" else poster) or None
