"""Wall time spent in the parts of a coupling interval.

``Coupler.timings`` and ``Coupler.concurrent_timings`` are ``Timings``: a dict of part ->
accumulated wall time [s], measured with ``time.perf_counter`` (a few calls per interval,
negligible). Each is used from one thread (the calling one, or the worker's).
"""

from __future__ import annotations

import time as wallclock


class _Timer:
    """Context manager adding the wall time of its block to one part of a ``Timings`` (a
    class rather than a generator-based context manager, one per part, made once: it is
    entered several times per interval). A block of a part inside another of the same part
    adds nothing: the outer block holds its time."""

    __slots__ = ("timings", "part", "start", "depth")

    def __init__(self, timings: "Timings", part: str):
        self.timings = timings
        self.part = part
        self.start = 0.0
        self.depth = 0

    def __enter__(self) -> "_Timer":
        if not self.depth:
            self.start = wallclock.perf_counter()
        self.depth += 1
        return self

    def __exit__(self, *exc) -> None:
        self.depth -= 1
        if not self.depth:
            self.timings[self.part] += wallclock.perf_counter() - self.start


class Timings(dict):
    """Accumulated wall time [s] per part, keyed by the part's name."""

    def __init__(self, parts):
        super().__init__((part, 0.0) for part in parts)
        self._timers = {part: _Timer(self, part) for part in self}

    def timer(self, part: str) -> _Timer:
        """Add the wall time of the block to ``part`` (one of the parts)."""
        return self._timers[part]

    def reset(self) -> None:
        """Every part back to zero."""
        for part in self:
            self[part] = 0.0
