"""One-line error messages: every bad input ends in exactly one line (docs/design.md, "Command line").

A value from a hostile file or command line may hold newlines, control characters or a million characters;
printed as they are, they would break the one-line contract (and a terminal). These helpers make any text
safe to put in a message.
"""

from __future__ import annotations

import re

MAX_SHOWN = 80  # characters of a user's value quoted in a message; the rest is elided

_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f\u2028\u2029]")


def one_line(text: str) -> str:
    """``text`` with every line break and control character escaped (``\\n``, ``\\x00``): one printable line."""
    return _CONTROL.sub(lambda m: m.group().encode("unicode_escape").decode("ascii"), text)


def shown(value: object, limit: int = MAX_SHOWN) -> str:
    """``repr(value)`` on one line, cut to ``limit`` characters: how a message quotes a user's value."""
    try:
        text = repr(value)
    except ValueError:  # an int too long for str() (Python's 4300-digit limit)
        return f"<{type(value).__name__} too long to show>"
    text = one_line(text)
    return text if len(text) <= limit else text[: limit - 3] + "..."
