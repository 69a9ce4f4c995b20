"""Values quoted in messages: bounded however large or deep they are."""

from __future__ import annotations

import reprlib
from typing import Any

__all__ = ["short"]

_REPR = reprlib.Repr()  # 3.11 takes no keywords
_REPR.maxlevel, _REPR.maxdict, _REPR.maxlist, _REPR.maxtuple = 2, 4, 4, 4
_REPR.maxstring, _REPR.maxother, _REPR.maxlong = 50, 50, 40


def short(value: Any) -> str:
    """A value for a message, bounded however large or deep it is (never the whole value)."""
    text = _REPR.repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
