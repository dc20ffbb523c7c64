"""Per-presentation media URLs: opaque, signed, bound to one user, one lease or test item, one side and one file.

An annotator never sees a clip's stored name or id. Each presentation (a lease's two clips, a
qualification item's two clips) gets its own URLs, ``/m/<token>``, where the token is signed with
django.core.signing (salt ``MEDIA_SALT``) and carries only: the holder kind (``l`` lease, ``q`` test
item), the holder's own token (a UUID the page already has), the screen side, the file (video or
poster), the user id and an expiry. The same clip shown twice (a gold pair and its honeypot, or
two annotators) gets unrelated URLs, and a honeypot's URLs look exactly like a production pair's.

The view (frontend.views.checked_media) reads the token, checks the signed-in user, and asks the
holder's owner whether the presentation is still live: ``lease_media_name`` below for leases,
qualification.selectors for test items. Only then is the file sent.
"""

from dataclasses import dataclass
from datetime import datetime
from functools import lru_cache

from django.core import signing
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


def media_url(*, kind: str, holder, side: str, file: str, user_id: int, expires_at: datetime) -> str:
    """The opaque URL of one file of one side of a presentation."""
    payload = {"k": kind, "h": str(holder).replace("-", ""), "s": side, "f": file, "u": user_id}
    payload["e"] = int(expires_at.timestamp())
    return _url_prefix() + signing.dumps(payload, salt=MEDIA_SALT, compress=False)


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
    try:
        data = signing.loads(token, salt=MEDIA_SALT)
        grant = MediaGrant(
            kind=data["k"], holder=data["h"], side=data["s"], file=data["f"], user_id=int(data["u"]), expires=data["e"]
        )
    except (signing.BadSignature, KeyError, TypeError, ValueError):
        return None
    if grant.kind not in (LEASE, ITEM) or grant.side not in SIDES or grant.file not in FILES:
        return None
    if not isinstance(grant.expires, int) or grant.expires < timezone.now().timestamp():
        return None
    return grant


def side_file_name(*, left_is_a: bool, side: str, names: dict[str, str]) -> str:
    """The stored name of one side's file, from the A and B names {"a": ..., "b": ...}."""
    return names["a"] if (side == "l") == left_is_a else names["b"]


def lease_media_name(*, grant: MediaGrant, user) -> str | None:
    """The stored name the grant opens, if its lease is the user's, live, and they may still work on the project."""
    field = FILES[grant.file]
    row = (
        Assignment.objects.filter(
            token=grant.holder,
            annotator_id=user.pk,
            state=Assignment.State.LIVE,
            expires_at__gt=timezone.now(),
            pair__project__memberships__user_id=user.pk,
            pair__project__memberships__status=Membership.Status.ACTIVE,
        )
        .values_list("left_is_a", f"pair__segment_a__clip__{field}", f"pair__segment_b__clip__{field}")
        .first()
    )
    if row is None:
        return None
    left_is_a, a, b = row
    return side_file_name(left_is_a=left_is_a, side=grant.side, names={"a": a, "b": b}) or None
