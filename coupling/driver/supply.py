"""Sediment supply: the spin-up controller of the grain count (DESIGN 4.5).

In the periodic domain the number of mobile grains sets the transport rate. Over each
control window the controller averages q_s = sum(V u_p)/(L_x W); the rate per grain
q_1 = q_s/N estimates the count N* = q_target/q_1 that would give the target, and the
controller moves N half-way toward it, by at most 15 % of N per window (at least one
grain): the flow takes about two seconds to adjust to a new grain load, so the controller
must be slower than that to avoid overshooting.
It is converged after two consecutive windows within half the tolerance of the target
(and not before the shortest spin-up); then, or at the longest spin-up, the count is frozen
for the measured phase.

Transport capacity. With inter-particle collisions more grains do not always carry more
sediment: beyond the flow's capacity added grains come to rest on the bed and q_s falls.
With ``detect_capacity`` (the collision model) the controller watches for it: when the
count has grown over three windows while q_s fell, it removes the slowest grains (those
at rest in the deposit) down to the count that gave the highest q_s and keeps that count
as a ceiling; once four windows at the ceiling stay below the target (after the shortest
spin-up) the count is frozen, and ``capacity_limited`` records that the case's q_s exceeds
what the model's flow can carry.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, fields

import numpy as np

log = logging.getLogger(__name__)

MAX_STEP = 0.15  # largest relative change of the grain count per control window
GAIN = 0.5  # fraction of the estimated correction applied per window: the flow lags the grains


def initial_grain_count(q_target: float, area: float, grain_volume: float, grain_speed: float) -> int:
    """Grains needed for q_target if each moves at ``grain_speed``: N = q A / (V u)."""
    return max(1, int(round(q_target * area / (grain_volume * max(grain_speed, 1e-3)))))


@dataclass
class SupplyController:
    """Adjusts the grain count during spin-up.

    Parameters
    ----------
    target : float
        Target q_s [m2/s].
    tolerance : float
        Relative tolerance.
    window : float
        Control window [s].
    max_time : float
        Longest spin-up [s].
    min_time : float
        Shortest spin-up [s]: the flow needs time to adjust to the grains.
    max_grains : int
        Largest grain count the controller may reach (0: no limit).
    detect_capacity : bool
        Watch for a transport capacity (collision model: added grains can deposit).
    """

    target: float
    tolerance: float
    window: float
    max_time: float
    min_time: float = 0.0
    max_grains: int = 0
    detect_capacity: bool = False
    frozen: bool = False
    converged: bool = False
    capacity_limited: bool = False
    history: list = field(default_factory=list)
    _sum: float = 0.0
    _n: int = 0
    _t_window: float = 0.0
    _good: int = 0
    _capped: int = 0

    def observe(self, q_s: float, n_grains: int, dt: float, time: float) -> int:
        """Add one interval; returns the change of grain count wanted now (0 most of the time)."""
        if self.frozen:
            return 0
        self._sum += q_s
        self._n += 1
        self._t_window += dt
        if self._t_window + 1e-12 < self.window:
            return 0
        q_mean = self._sum / self._n
        self._sum, self._n, self._t_window = 0.0, 0, 0.0
        error = (q_mean - self.target) / self.target
        self.history.append((time, n_grains, q_mean))
        log.info("spin-up t = %.3f s: %d grains, q_s = %.3e m2/s (target %.3e, %+.1f %%)",
                 time, n_grains, q_mean, self.target, 100 * error)
        # converged within half the tolerance: the flow keeps adjusting slowly after the
        # count is frozen, and the measured phase must still meet the tolerance
        if abs(error) <= 0.5 * self.tolerance:
            self._good += 1
            if self._good >= 2 and time >= self.min_time:
                self.converged = True
                self.frozen = True
                return 0
        else:
            self._good = 0
        if time >= self.max_time:
            self.frozen = True
            log.warning("spin-up stopped at the longest spin-up time %.2f s, %.1f %% off the target",
                        self.max_time, 100 * error)
            return 0
        if self.capacity_limited and error < -self.tolerance and n_grains >= self.max_grains:
            self._capped += 1
            if self._capped >= 4 and time >= self.min_time:
                self.frozen = True
                log.warning("spin-up ends at the transport capacity: q_s = %.3e m2/s with %d grains, "
                            "%.1f %% below the target", q_mean, n_grains, -100 * error)
            return 0
        if error < -self.tolerance and not self.capacity_limited and self._at_capacity(n_grains):
            return self._fall_back(n_grains)
        if abs(error) <= 0.25 * self.tolerance:
            return 0
        if n_grains == 0:
            return 1
        per_grain = q_mean / n_grains
        wanted = self.target / per_grain if per_grain > 0 else (1 + MAX_STEP) * n_grains
        change = GAIN * (wanted - n_grains)
        limit = max(1.0, MAX_STEP * n_grains)
        change = max(-limit, min(limit, change))
        step = int(math.copysign(max(1, round(abs(change))), change)) if change else 0
        if self.max_grains and n_grains + step > self.max_grains:
            step = self.max_grains - n_grains
        return step

    def _at_capacity(self, n_grains: int) -> bool:
        if self.max_grains and n_grains >= self.max_grains:
            return True
        if not self.detect_capacity:
            return False
        h = self.history[-4:]
        if len(h) < 4:
            return False
        counts = [row[1] for row in h]
        rates = [row[2] for row in h]
        return all(b > a for a, b in zip(counts, counts[1:])) and rates[-1] < rates[0]

    def _fall_back(self, n_grains: int) -> int:
        best_time, best_n, best_q = max(self.history, key=lambda row: row[2])
        self.capacity_limited = True
        self.max_grains = int(best_n)
        log.warning("transport capacity reached: adding grains no longer raises q_s (highest %.3e m2/s "
                    "with %d grains, target %.3e); the slowest grains are removed down to %d, which is "
                    "now the largest count allowed", best_q, best_n, self.target, best_n)
        return int(best_n) - n_grains

    def state_dict(self) -> dict:
        """Every field as plain data; ``history`` as columns ``time`` [s], ``n_grains``,
        ``q_s`` [m2/s]."""
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "history":
                out[f.name] = {"time": np.array([row[0] for row in value], dtype=float),
                               "n_grains": np.array([row[1] for row in value], dtype=np.int64),
                               "q_s": np.array([row[2] for row in value], dtype=float)}
            elif isinstance(value, bool):
                out[f.name] = bool(value)
            else:
                out[f.name] = int(value) if f.type == "int" else float(value)
        return out

    def load_state_dict(self, state: dict) -> None:
        """Continue from a ``state_dict`` (its fields, no others)."""
        for f in fields(self):
            value = state[f.name]
            if f.name == "history":
                value = [(float(t), int(n), float(q)) for t, n, q in
                         zip(value["time"].tolist(), value["n_grains"].tolist(), value["q_s"].tolist())]
            elif f.type == "bool":
                value = bool(value)
            else:
                value = int(value) if f.type == "int" else float(value)
            setattr(self, f.name, value)
