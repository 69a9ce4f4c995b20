"""What messages quote: values bounded however large or deep they are, and the nearest
name to a misspelt one."""

from __future__ import annotations

import reprlib
from collections.abc import Iterable
from typing import Any

__all__ = ["did_you_mean", "short"]

_REPR = reprlib.Repr()  # 3.11 takes no keywords
_REPR.maxlevel, _REPR.maxdict, _REPR.maxlist, _REPR.maxtuple = 2, 4, 4, 4
_REPR.maxstring, _REPR.maxother, _REPR.maxlong = 50, 50, 40


def short(value: Any) -> str:
    """A value for a message, bounded however large or deep it is (never the whole value)."""
    text = _REPR.repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """``"; did you mean 'x'?"`` for the choice nearest ``word``, or nothing if none is near."""
    import difflib

    close = difflib.get_close_matches(str(word), list(choices), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""
