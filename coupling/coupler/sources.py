"""The fluid side of one coupling interval: from the projected cell totals to the fluid's sources.

- ``x_average_sources``: the cell totals replaced by their mean along x (``coupling.
  x_average_sources``, nx > 1): every column of a row gets the row's mean, so the totals of
  each row are kept.
- ``SourceAverage``: the running average in time of the cell totals (DESIGN 3.2), with the
  zero-sum correction that delivers the instantaneous total force every interval.
- ``fluid_sources``: the source fields of the fluid equations from the averaged totals.
- ``Exchange``: the momentum the two phases exchanged over the last interval.

Source averaging. With a = min(1, dt_c / T) (T = ``source_window``; a = 1 for the first
interval and for T = 0), each average follows

    A_n = A_(n-1) + a (X_n - A_(n-1)),

and the force delivered to the cells is the averaged force plus the missing total spread
with the averaged grain volume,

    D_n = A_n + (sum X_n - sum A_n) V_n / sum V_n,

so that sum D_n = sum X_n: averaged shape, exact momentum (the fluid receives in every
interval the impulse the grains received). Without any averaged grain volume the
instantaneous force is delivered as it is.

Pure numpy: nothing here calls the engine.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cfd.state import Sources

#: Cap of the solid fraction of a cell given to the fluid [-].
MAX_CONCENTRATION = 0.95


@dataclass
class Exchange:
    """Momentum exchanged over the last interval [N s], summed over all ranks.

    ``particles`` is the impulse LIGGGHTS gave the grains through the drag hook,
    ``fluid`` the impulse the fluid received from the sources (x, y components).
    """

    particles: np.ndarray
    fluid: np.ndarray

    @property
    def relative_error(self) -> float:
        scale = float(np.max(np.abs(self.particles))) or 1.0
        return float(np.max(np.abs(self.particles + self.fluid))) / scale


def x_average_sources(force: np.ndarray, volume: np.ndarray, work: np.ndarray):
    """The cell totals with every column replaced by the mean of its row (copies).

    Parameters
    ----------
    force : (ny, nx, 2) force on the grains per cell [N]
    volume : (ny, nx) grain volume per cell [m3]
    work : (ny, nx) rate of work of the fluctuating drag per cell [W]

    Returns
    -------
    force, volume, work : the same shapes, constant along x; each row's total is kept.
    """
    return tuple(np.broadcast_to(a.mean(axis=1, keepdims=True), a.shape).copy() for a in (force, volume, work))


class SourceAverage:
    """Running averages in time of the projected cell totals (see the module docstring).

    Parameters
    ----------
    shape : (ny, nx) of the fluid grid
    window : averaging time T [s] (0: no averaging)
    interval : coupling interval dt_c [s]

    Attributes
    ----------
    force : (ny, nx, 2) averaged force on the grains per cell [N]
    volume : (ny, nx) averaged grain volume per cell [m3]
    work : (ny, nx) averaged rate of work of the fluctuating drag per cell [W]
    started : whether an interval has been averaged yet
    """

    def __init__(self, shape: tuple[int, int], window: float, interval: float):
        self.window = window
        self.interval = interval
        self.force = np.zeros(tuple(shape) + (2,))
        self.volume = np.zeros(shape)
        self.work = np.zeros(shape)
        self.started = False

    @property
    def weight(self) -> float:
        """The weight a of the newest interval in the averages [-]."""
        if self.window <= 0.0 or not self.started:
            return 1.0
        return min(1.0, self.interval / self.window)

    def update(self, force: np.ndarray, volume: np.ndarray, work: np.ndarray) -> np.ndarray:
        """Add one interval's cell totals; returns the force to deliver (cell totals, x and y) [N]."""
        a = self.weight
        self.force += a * (force - self.force)
        self.volume += a * (volume - self.volume)
        self.work += a * (work - self.work)
        self.started = True
        delivered = self.force.copy()
        missing = force.sum(axis=(0, 1)) - delivered.sum(axis=(0, 1))
        total_volume = self.volume.sum()
        if total_volume > 0.0:
            delivered += missing[None, None, :] * (self.volume / total_volume)[..., None]
        else:
            delivered = force.copy()
        return delivered


def cell_concentration(volume: np.ndarray, cell_volumes: np.ndarray) -> np.ndarray:
    """Solid fraction C of the cells from the grain volume in them, capped at ``MAX_CONCENTRATION``."""
    return np.clip(volume / cell_volumes, 0.0, MAX_CONCENTRATION)


def fluid_sources(delivered: np.ndarray, work: np.ndarray, concentration: np.ndarray,
                  cell_volumes: np.ndarray, density: float) -> Sources:
    """The fluid's sources from the cell totals (DESIGN 3).

    F = -D / V_cell (the fluid receives minus the force on the grains), S_k = W / (rho (1 - C) V_cell).

    Parameters
    ----------
    delivered : (ny, nx, 2) force on the grains to deliver per cell [N]
    work : (ny, nx) rate of work of the fluctuating drag per cell [W]
    concentration : (ny, nx) solid fraction C [-]
    cell_volumes : (ny, nx) [m3]
    density : fluid density rho [kg/m3]
    """
    F_fluid = -delivered / cell_volumes[..., None]
    S_k = work / (density * (1.0 - concentration) * cell_volumes)
    return Sources(F_x=F_fluid[..., 0], F_y=F_fluid[..., 1], S_k=S_k, C=concentration)
