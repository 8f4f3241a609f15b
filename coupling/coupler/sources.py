"""The fluid side of one coupling interval: what the exchange between the phases holds.

- ``SourceAverage``: the running average in time of the projected grain volume and rate of
  work of the fluctuating drag (DESIGN 3.2: the solid fraction C and the turbulence source
  S_k are ensemble quantities). The drag is *not* averaged: it enters the fluid as the
  instantaneous semi-implicit K (U_p - U) of the interval, so that the fluid receives
  exactly minus what the grains receive (``coupler.Coupler._set_fluid_sources``).
- ``x_average``: the mean of cell totals along x, the same for a column alone or in a stack.
- ``cell_concentration``: C from the grain volume, capped at random close packing.
- ``Exchange``: the momentum the two phases exchanged over the last interval, the fluid's
  side measured from what its equation applied (``cfd.state.AppliedExchange``).
- ``ExchangeRecord``: the largest relative mismatch of any interval of a run and the
  cumulative one.

Averaging. With a = min(1, dt_c / T) (T = ``source_window``; a = 1 for the first interval
and for T = 0), each average follows A_n = A_(n-1) + a (X_n - A_(n-1)).

Pure numpy: nothing here calls the engine.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cfd.state import MAX_SOLID_FRACTION


@dataclass
class Exchange:
    """Momentum exchanged over the last interval [N s], summed over all ranks.

    ``particles`` is the impulse LIGGGHTS gave the grains through the drag hook (x, y),
    ``fluid`` the impulse the fluid equation applied (``None``: one-way, nothing is
    exchanged); ``components`` how many of (x, y) the fluid has an equation for (1 for the
    1DV model, whose bed-normal force goes into the hydrostatic pressure; 2 when nx > 1).
    """

    particles: np.ndarray
    fluid: np.ndarray | None
    components: int = 1

    @property
    def exchanged(self) -> bool:
        return self.fluid is not None

    @property
    def relative_error(self) -> float | None:
        """max |particles + fluid| / max |particles| over the components (None: one-way)."""
        if self.fluid is None:
            return None
        return _relative_error(self.particles.tolist(), self.fluid.tolist(), self.components)


class ExchangeRecord:
    """The exchange over a run: the largest relative mismatch of an interval (``max``) and
    the cumulative one, max |sum_n (p_n + f_n)| / max sum_n |p_n| over the components
    (``cumulative``); both None while nothing was exchanged.

    ``sum`` and ``scale`` (x, y) are lists of Python floats (added as numpy adds float64, with
    none of its per-element cost); ``state_dict`` gives them as arrays.
    """

    def __init__(self):
        self.max: float | None = None
        self.sum = [0.0, 0.0]
        self.scale = [0.0, 0.0]
        self.intervals = 0

    def add(self, exchange: Exchange) -> None:
        particles, fluid = exchange.particles.tolist(), exchange.fluid.tolist()
        error = _relative_error(particles, fluid, exchange.components)  # exchange.relative_error
        self.max = error if self.max is None else max(self.max, error)
        for i in range(exchange.components):  # one or two: element by element
            p = particles[i]
            self.sum[i] += p + fluid[i]
            self.scale[i] += abs(p)
        self.intervals += 1

    @property
    def cumulative(self) -> float | None:
        if self.max is None:
            return None
        return float(np.max(np.abs(self.sum))) / (float(np.max(self.scale)) or 1.0)

    def state_dict(self) -> dict:
        return {"max": self.max, "sum": np.array(self.sum), "scale": np.array(self.scale),
                "intervals": self.intervals}

    def load_state_dict(self, state: dict) -> None:
        self.max = None if state["max"] is None else float(state["max"])
        self.sum = np.array(state["sum"], dtype=float).tolist()
        self.scale = np.array(state["scale"], dtype=float).tolist()
        self.intervals = int(state["intervals"])


class SourceAverage:
    """Running averages in time of the projected grain volume and work (module docstring).

    Parameters
    ----------
    shape : (ny, nx) of the fluid grid
    window : averaging time T [s] (0: no averaging)
    interval : coupling interval dt_c [s]

    Attributes
    ----------
    volume : (ny, nx) averaged grain volume per cell [m3]
    work : (ny, nx) averaged rate of work of the fluctuating drag per cell [W]
    started : whether an interval has been averaged yet
    """

    def __init__(self, shape: tuple[int, int], window: float, interval: float):
        self.window = window
        self.interval = interval
        self.volume = np.zeros(shape)
        self.work = np.zeros(shape)
        self.started = False

    @property
    def weight(self) -> float:
        """The weight a of the newest interval in the averages [-]."""
        if self.window <= 0.0 or not self.started:
            return 1.0
        return min(1.0, self.interval / self.window)

    def update(self, volume: np.ndarray, work: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Add one interval's cell totals; returns the averages (volume [m3], work [W])."""
        a = self.weight
        return self.add_volume(volume, a), self.add_work(work, a)

    def add_volume(self, volume: np.ndarray, a: float) -> np.ndarray:
        """The volume half of ``update``, with the weight ``a`` of the interval (``weight``
        before either half); returns the averaged volume [m3]."""
        self.volume += a * (volume - self.volume)
        self.started = True
        return self.volume

    def add_work(self, work: np.ndarray, a: float) -> np.ndarray:
        """The work half of ``update`` (the coupler adds it later, beside the DEM: only the
        turbulence equations read it), with the same ``a``; returns the averaged work [W]."""
        self.work += a * (work - self.work)
        self.started = True
        return self.work


def _relative_error(particles: list[float], fluid: list[float], components: int) -> float:
    """max |p + f| / max |p| over the first ``components`` (one or two) of the impulses
    ``particles`` and ``fluid`` (``Exchange.relative_error``), in Python floats, with the
    operations numpy's ``np.max(np.abs(...))`` would do on them: the largest value, NaN if one
    is (a max |p| of 0 divides by 1)."""
    largest_sum, largest = abs(particles[0] + fluid[0]), abs(particles[0])
    for i in range(1, components):
        total, value = abs(particles[i] + fluid[i]), abs(particles[i])
        if total > largest_sum or total != total:
            largest_sum = total
        if value > largest or value != value:
            largest = value
    return largest_sum / (largest or 1.0)


def x_average(cells: np.ndarray) -> np.ndarray:
    """The mean along x (axis 1) of cell totals (ny, nx, m), broadcast back to (ny, nx, m) (a
    new array): the cells of a layer alike (``coupling.x_average_sources``).

    Added cell by cell along x, as numpy reduces ``cells.mean(axis=1)`` of several columns
    (its pairwise summation along a contiguous axis would add one column alone in another
    order): the mean of a column does not depend on the columns projected with it.
    """
    total = cells[:, 0].copy()
    for i in range(1, cells.shape[1]):
        total += cells[:, i]
    total /= cells.shape[1]
    return np.broadcast_to(total[:, None], cells.shape).copy()


def cell_concentration(volume: np.ndarray, cell_volumes: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Solid fraction C of the cells from the grain volume in them, capped at random close
    packing ``cfd.state.MAX_SOLID_FRACTION`` (the one cap of the fluid and the drag law);
    written into ``out`` when given."""
    C = np.divide(volume, cell_volumes, out=out)
    return C.clip(0.0, MAX_SOLID_FRACTION, out=C)
