"""Identifiers and names a person reads (usernames, device names and serials): no invisible characters.

A right-to-left override (U+202E) makes ``admin\u202egnp.exe`` display as ``adminexe.png``; zero-width
characters make two different names look the same; control characters break terminals and logs. So every
character of Unicode category Cc (control), Cf (format: bidi controls, zero-width joiners, soft hyphen, ...),
Cs (surrogate), Co (private use) or Zl/Zp (line and paragraph separators) is refused, and the refusal names
each one in plain words.
"""

from __future__ import annotations

import unicodedata

REFUSED_CATEGORIES = {
    "Cc": "control character",
    "Cf": "invisible formatting character",
    "Cs": "surrogate",
    "Co": "private-use character",
    "Zl": "line separator",
    "Zp": "paragraph separator",
}
"""Unicode general categories refused in identifiers, with what to call them in a message."""


def _describe(char: str) -> str:
    name = unicodedata.name(char, "")
    kind = REFUSED_CATEGORIES[unicodedata.category(char)]
    return f"U+{ord(char):04X} {name} ({kind})" if name else f"U+{ord(char):04X} ({kind})"


def invisible_characters(value: str) -> list[str]:
    """Each refused character of ``value``, described (``U+202E RIGHT-TO-LEFT OVERRIDE (...)``), in order."""
    return [_describe(char) for char in value if unicodedata.category(char) in REFUSED_CATEGORIES]


def identifier_problem(value: str) -> str | None:
    """Why ``value`` is refused as a person-visible identifier, in plain words, or None if it is fine."""
    found = invisible_characters(value)
    if not found:
        return None
    return (
        "must not contain invisible or control characters (they can make a name look like another one); "
        f"found {', '.join(dict.fromkeys(found))}"
    )


def check_identifier(value: str, what: str) -> str:
    """``value`` if it is a fine identifier.

    Args:
        value: the identifier.
        what: what it is, for the message (e.g. ``username``).

    Raises:
        ValueError: it holds a refused character (the message names it).
    """
    problem = identifier_problem(value)
    if problem is not None:
        raise ValueError(f"{what} {problem}")
    return value
