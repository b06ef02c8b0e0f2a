"""The one error type of the bag package, and its one-line messages."""

from __future__ import annotations


class BagError(RuntimeError):
    """A bag that cannot be read or written; the message is one line, for the user."""


def oneline(exc: BaseException) -> str:
    """``exc`` as one line of at most 300 characters (its type name if it has no text)."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 300 else text[:297] + "..."
