"""Where a run's wall time goes: :class:`Timings`, filled by ``Runner.execute(..., timings=...)``."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")

PARTS = ("control", "plant")
"""``control``: skill, controller and learners (one control step); ``plant``: the plant step."""


class Timings:
    """Wall time (s) and calls of the runner's :data:`PARTS`, accumulated over every timed step.

    Timing costs about a microsecond per part and step (two clock reads and a Python call), so time
    a separate stretch of a run when its total wall time is what is measured.
    """

    def __init__(self) -> None:
        self.seconds = dict.fromkeys(PARTS, 0.0)
        self.calls = dict.fromkeys(PARTS, 0)

    def timed(self, part: str, fn: Callable[..., T]) -> Callable[..., T]:
        """``fn``, its calls timed as ``part``."""
        if part not in PARTS:
            raise ValueError(f"part: expected one of {PARTS}, got {part!r}")
        clock = time.perf_counter

        def timed_fn(*args) -> T:
            tic = clock()
            out = fn(*args)
            self.seconds[part] += clock() - tic
            self.calls[part] += 1
            return out

        return timed_fn

    def per_call_us(self) -> dict[str, float]:
        """Mean microseconds per call of each part (0 for a part not called)."""
        return {p: self.seconds[p] / self.calls[p] * 1e6 if self.calls[p] else 0.0 for p in PARTS}
