"""The one rule for a new username: NFKC-normalised, printable, no markup, and letters of one script.

A username is shown to project managers beside other people's; one that holds a right-to-left
override, a zero-width character, markup, or Cyrillic letters among Latin ones can pass for
someone else. So every place that creates an account (annotator sign-up, the join page, the
admin's user forms) calls ``username_normalize`` and stores what it returns.

Example::

    username_normalize("ｊｏｈｎ")     # "john" (NFKC folds full-width letters)
    username_normalize("jоhn")          # ClipwiseError: Latin and Cyrillic letters mixed
"""

import re
import unicodedata

from annotation.core.errors import ClipwiseError

#: The column's length (auth_user.username).
USERNAME_MAX_LENGTH = 150
#: Characters that make markup; refused even though pages escape them.
_MARKUP = frozenset("<>&\"'")
#: Django's own rule for the characters of a username (UnicodeUsernameValidator).
_ALLOWED = re.compile(r"^[\w.@+-]+\Z")
#: Bidirectional controls, named in the refusal (they are format characters, category Cf).
_BIDI = frozenset("\u202a\u202b\u202c\u202d\u202e\u2066\u2067\u2068\u2069\u200e\u200f\u061c")
#: Scripts that are written together and do not pass for Latin (Unicode's "highly restrictive" sets).
_COMPATIBLE = (
    frozenset({"LATIN", "CJK", "HIRAGANA", "KATAKANA"}),
    frozenset({"LATIN", "CJK", "BOPOMOFO"}),
    frozenset({"LATIN", "CJK", "HANGUL"}),
)


def _script(char: str) -> str | None:
    """The script of a letter from its Unicode name (LATIN, CYRILLIC, GREEK, CJK...); None for other characters."""
    if not char.isalpha():
        return None
    name = unicodedata.name(char, "")
    first = name.split(" ", 1)[0]
    return first or None


def _refuse(message: str) -> ClipwiseError:
    return ClipwiseError(message, field="username", code="invalid_username")


def username_normalize(raw: str) -> str:
    """The username to store for what a person typed; raises ClipwiseError (field username) when it is refused.

    Refused: empty; longer than 150 characters; NUL, control, format or bidirectional characters;
    markup characters (<>&"'); anything but letters, digits and @.+-_; letters of scripts that are
    not written together (Latin with Cyrillic or Greek, say).
    """
    if not isinstance(raw, str):
        raise _refuse("Choose a username.")
    if "\x00" in raw:
        raise _refuse("The username holds a NUL character; type it again without it.")
    name = unicodedata.normalize("NFKC", raw).strip()
    if not name:
        raise _refuse("Choose a username.")
    if len(name) > USERNAME_MAX_LENGTH:
        raise _refuse(f"The username is {len(name)} characters long; the limit is {USERNAME_MAX_LENGTH}.")
    if any(c in _BIDI for c in name):
        raise _refuse("The username holds a bidirectional control (a right-to-left override or mark); remove it.")
    if any(unicodedata.category(c).startswith("C") for c in name):
        raise _refuse("The username holds an invisible or control character; type it again without it.")
    markup = sorted({c for c in name if c in _MARKUP})
    if markup:
        raise _refuse(f"The username holds {' '.join(markup)}; use letters, digits and @ . + - _ only.")
    if not _ALLOWED.match(name):
        raise _refuse("The username may hold letters, digits and @ . + - _ only (no spaces).")
    scripts = {s for s in map(_script, name) if s}
    if len(scripts) > 1 and not any(scripts <= allowed for allowed in _COMPATIBLE):
        shown = " and ".join(s.title() for s in sorted(scripts))
        raise _refuse(
            f"The username mixes {shown} letters, which can pass for another name; use the letters of one script."
        )
    return name
