"""The emergency stop: latched by any trigger, cleared only by an explicit reset."""

from __future__ import annotations


class EStop:
    """A latch: :meth:`trigger` sets it (with who/why), :meth:`reset` is the only way out."""

    def __init__(self) -> None:
        self.latched = False
        self.reason = ""
        self.count = 0

    def trigger(self, reason: str) -> bool:
        """Latch for ``reason``; True if it was not latched already."""
        self.count += 1
        if self.latched:
            return False
        self.latched, self.reason = True, reason
        return True

    def reset(self) -> bool:
        """Clear the latch; True if it was latched."""
        was = self.latched
        self.latched, self.reason = False, ""
        return was
