"""The run driver: ``Simulation(coupler, stop_time)`` with callbacks on schedules.

In the style of Oceananigans' ``Simulation``: callbacks (statistics, output writers,
the spin-up controller, a NaN check, progress) are ordinary functions attached with a
schedule -- every N intervals, every T simulated seconds, or every wall-clock minute --
and ``run()`` is wrapped in ``try/finally`` so that the finalisers run (files closed and
consistent) however the loop ends.
"""

from __future__ import annotations

import logging
import time as wallclock
from dataclasses import dataclass, field
from typing import Callable

log = logging.getLogger(__name__)


class IterationInterval:
    """Due every ``n`` coupling intervals."""

    def __init__(self, n: int):
        if n < 1:
            raise ValueError(f"IterationInterval n = {n} must be >= 1")
        self.n = int(n)

    def due(self, sim: "Simulation") -> bool:
        return sim.iteration % self.n == 0


class TimeInterval:
    """Due every ``dt`` seconds of simulated time (at the first interval that reaches it)."""

    def __init__(self, dt: float):
        if not dt > 0:
            raise ValueError(f"TimeInterval dt = {dt} must be > 0 s")
        self.dt = float(dt)
        self.next = None

    def due(self, sim: "Simulation") -> bool:
        if self.next is None:
            self.next = sim.start_time + self.dt
        if sim.time + 1e-12 >= self.next:
            while self.next <= sim.time + 1e-12:
                self.next += self.dt
            return True
        return False

    def state_dict(self) -> dict:
        """The next due time (None before the first check), for checkpoints."""
        return {"next": self.next}

    def load_state_dict(self, state: dict) -> None:
        self.next = state["next"]


class WallTimeInterval:
    """Due every ``seconds`` of wall-clock time."""

    def __init__(self, seconds: float):
        self.seconds = float(seconds)
        self.last = wallclock.monotonic()

    def due(self, sim: "Simulation") -> bool:
        now = wallclock.monotonic()
        if now - self.last >= self.seconds:
            self.last = now
            return True
        return False


@dataclass
class Callback:
    func: Callable[["Simulation"], None]
    schedule: object
    name: str = ""


class StopRun(Exception):
    """Raised by a callback to end the run cleanly (the message says why)."""


@dataclass
class Simulation:
    """Advance a model (anything with ``step()`` and ``time``) to ``stop_time``.

    Parameters
    ----------
    model : object
        The coupler (``step()``, ``time``, ``interval``).
    stop_time : float
        Simulated time at which to stop [s].
    """

    model: object
    stop_time: float
    callbacks: list = field(default_factory=list)
    finalizers: list = field(default_factory=list)
    iteration: int = 0
    start_time: float = 0.0
    wall_start: float = 0.0
    stop_reason: str = ""

    @property
    def time(self) -> float:
        return self.model.time

    @property
    def wall_time(self) -> float:
        return wallclock.monotonic() - self.wall_start

    def add_callback(self, func, schedule, name: str = "") -> None:
        self.callbacks.append(Callback(func, schedule, name or getattr(func, "__name__", "callback")))

    def add_finalizer(self, func) -> None:
        """Called once when ``run`` ends, however it ends (in the order added)."""
        self.finalizers.append(func)

    def state_dict(self) -> dict:
        """Iteration count, start time and the state of every schedule that has one."""
        return {"iteration": int(self.iteration), "start_time": float(self.start_time),
                "schedules": {cb.name: cb.schedule.state_dict() for cb in self.callbacks
                              if hasattr(cb.schedule, "state_dict")}}

    def load_state_dict(self, state: dict) -> None:
        """Continue a simulation saved with ``state_dict`` (callbacks attached as before)."""
        self.iteration = int(state["iteration"])
        self._resumed_start = float(state["start_time"])
        for cb in self.callbacks:
            if hasattr(cb.schedule, "load_state_dict"):
                cb.schedule.load_state_dict(state["schedules"][cb.name])

    def run(self) -> str:
        """Run to ``stop_time``; returns why it stopped (``"stop_time"`` or a callback's reason)."""
        self.wall_start = wallclock.monotonic()
        self.start_time = getattr(self, "_resumed_start", None)
        if self.start_time is None:
            self.start_time = self.model.time
        self.stop_reason = ""
        try:
            while self.model.time + 0.5 * self.model.interval < self.stop_time:
                self.model.step()
                self.iteration += 1
                for cb in self.callbacks:
                    if cb.schedule.due(self):
                        cb.func(self)
            self.stop_reason = "stop_time"
        except StopRun as stop:
            self.stop_reason = str(stop)
            log.info("run stopped: %s", stop)
        finally:
            if not self.stop_reason:
                self.stop_reason = "interrupted"
            for fin in self.finalizers:
                try:
                    fin(self)
                except Exception:  # a failing finaliser must not hide the others
                    log.exception("finaliser %s failed", getattr(fin, "__name__", fin))
        return self.stop_reason
