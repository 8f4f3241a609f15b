"""Sediment supply: the spin-up controller of the grain count (DESIGN 4.5).

In the periodic domain the number of mobile grains sets the transport rate. Over each
control window the controller averages q_s = sum(V u_p)/(L_x W); the rate per grain
q_1 = q_s/N estimates the count N* = q_target/q_1 that would give the target, and the
controller moves N toward it (at most by half of N per window, at least one grain). It
is converged after two consecutive windows within the tolerance of the target; then,
or at the longest spin-up, the count is frozen for the measured phase.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

log = logging.getLogger(__name__)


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
    """

    target: float
    tolerance: float
    window: float
    max_time: float
    min_time: float = 0.0
    frozen: bool = False
    converged: bool = False
    history: list = field(default_factory=list)
    _sum: float = 0.0
    _n: int = 0
    _t_window: float = 0.0
    _good: int = 0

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
        if abs(error) <= self.tolerance:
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
        if abs(error) <= 0.5 * self.tolerance or n_grains == 0 and q_mean == 0:
            return 0 if n_grains else 1
        per_grain = q_mean / n_grains if n_grains else 0.0
        wanted = self.target / per_grain if per_grain > 0 else 2 * max(n_grains, 1)
        change = wanted - n_grains
        limit = max(1.0, 0.5 * n_grains)
        change = max(-limit, min(limit, change))
        return int(math.copysign(max(1, round(abs(change))), change)) if change else 0

    def state_dict(self) -> dict:
        return dict(self.__dict__)

    def load_state_dict(self, state: dict) -> None:
        self.__dict__.update(state)
