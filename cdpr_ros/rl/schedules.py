"""Learning-rate schedules (SB3 calls them with ``progress_remaining`` going 1 -> 0)."""

from __future__ import annotations

import math
from collections.abc import Callable


def cosine_warmup(lr0: float, warmup: float = 0.01, floor: float = 0.1) -> Callable[[float], float]:
    """The paper's schedule: linear warm-up over ``warmup`` of training, then a cosine decay
    from ``lr0`` to ``floor * lr0``. With ``d = 1 - progress_remaining``:
    ``lr0 d / w`` while ``d < w``, else ``floor lr0 + (1 - floor) lr0 (1 + cos(pi (d - w)
    / (1 - w))) / 2``."""
    if not lr0 > 0 or not 0 < warmup < 1 or not 0 <= floor <= 1:
        raise ValueError("need lr0 > 0, 0 < warmup < 1, 0 <= floor <= 1")

    def schedule(progress_remaining: float) -> float:
        d = 1.0 - progress_remaining
        if d < warmup:
            return lr0 * d / warmup
        return floor * lr0 + (1 - floor) * lr0 * (1 + math.cos(math.pi * (d - warmup)
                                                                / (1 - warmup))) / 2

    return schedule
