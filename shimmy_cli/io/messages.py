"""What messages quote: values bounded however large or deep they are, and the nearest
name to a misspelt one."""

from __future__ import annotations

import reprlib
from collections.abc import Iterable
from typing import Any

__all__ = ["did_you_mean", "one_line", "printable", "short", "shown_path"]

_REPR = reprlib.Repr()  # 3.11 takes no keywords
_REPR.maxlevel, _REPR.maxdict, _REPR.maxlist, _REPR.maxtuple = 2, 4, 4, 4
_REPR.maxstring, _REPR.maxother, _REPR.maxlong = 50, 50, 40


#: Characters a message never writes raw, as escapes: C0 and C1 controls, DEL, and
#: Unicode's line and paragraph separators (a file name's \r or escape sequence would
#: rewrite the terminal's line, or read as a second message).
_CONTROLS = {c: f"\\x{c:02x}" for c in (*range(0x20), *range(0x7F, 0xA0))}
_CONTROLS.update({0x2028: "\\u2028", 0x2029: "\\u2029"})
#: The same but newline and tab, which a message of several lines lays out with.
_CONTROLS_BUT_LAYOUT = {c: e for c, e in _CONTROLS.items() if c not in (9, 10)}


def one_line(text: str) -> str:
    """``text`` with every control character escaped, newline and tab too: a file name or a
    command-line word in a one-line message (a newline would read as two messages)."""
    return text.translate(_CONTROLS)


def printable(message: str) -> str:
    """``message`` with its control characters escaped (``\\r`` as ``\\x0d``), but newline
    and tab: a message of several lines, each printable."""
    return message.translate(_CONTROLS_BUT_LAYOUT)


def shown_path(path: Any) -> str:
    """A file name for a message, on one line (:func:`one_line`)."""
    return one_line(str(path))


def short(value: Any) -> str:
    """A value for a message, bounded however large or deep it is (never the whole value)."""
    text = _REPR.repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """``"; did you mean 'x'?"`` for the choice nearest ``word``, or nothing if none is near."""
    import difflib

    close = difflib.get_close_matches(str(word), list(choices), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""
