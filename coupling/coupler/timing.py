"""Wall time spent in the parts of a coupling interval.

``Coupler.timings`` and ``Coupler.concurrent_timings`` are ``Timings``: a dict of part ->
accumulated wall time [s], measured with ``time.perf_counter`` (a few calls per interval,
negligible).
"""

from __future__ import annotations

import time as wallclock
from contextlib import contextmanager


class Timings(dict):
    """Accumulated wall time [s] per part, keyed by the part's name."""

    def __init__(self, parts):
        super().__init__((part, 0.0) for part in parts)

    @contextmanager
    def timer(self, part: str):
        """Add the wall time of the block to ``part``."""
        t0 = wallclock.perf_counter()
        try:
            yield
        finally:
            self[part] += wallclock.perf_counter() - t0

    def reset(self) -> None:
        """Every part back to zero."""
        for part in self:
            self[part] = 0.0
