"""An imposed rough-wall log-law flow, for one-way coupled runs.

The appendix of Yeganeh-Bakhtiary, Gotoh & Sakai (2000) demonstrates the granular
model under a *given* log-law flow; imposing the flow separates the effect of the
particle feedback. This class offers the part of ``FlowModel``'s interface the
coupler uses; ``advance`` only moves the clock.

Fields (y above the bed level, h the depth, u* = sqrt(g h i_b)):

- U = (u*/kappa) ln(30 y/k_s) for y > k_s/30, 0 below (inside the bed);
- k = 4.78 u*^2 exp(-2 y/h) (Nezu & Nakagawa 1993), vanishing inside the bed;
- nu_t = kappa u* y (1 - y/h), so that -<uv> = nu_t dU/dy = u*^2 (1 - y/h);
- eps = C_mu k^2 / nu_t, consistent with the k-epsilon closure.
"""

from __future__ import annotations

import math

import numpy as np

from cfd.config import FlowConfig, KEpsilonConstants
from cfd.diagnostics import log_law_velocity
from cfd.kepsilon import K_FLOOR, NU_T_FLOOR
from cfd.grid import Grid
from cfd.state import FlowState, Sources



def log_law_state(grid: Grid, config: FlowConfig, time: float = 0.0) -> FlowState:
    """The imposed flow on the staggered grid (U on x-faces at the cell-centre heights)."""
    u_star = config.shear_velocity
    kappa = config.constants.kappa
    h = config.depth
    y = np.broadcast_to(grid.y_centres[:, None], (grid.ny, grid.nx))
    y0 = config.roughness / 30.0
    U = np.where(y > y0, log_law_velocity(np.maximum(y, y0), u_star, config.roughness, kappa), 0.0)
    # inside the bed (y <= k_s/30, an erodible deposit) the water is at rest: no turbulence
    k = np.where(y > y0, 4.78 * u_star ** 2 * np.exp(-2.0 * np.maximum(y, 0.0) / h), K_FLOOR)
    nu_t = np.where(y > y0, np.maximum(kappa * u_star * y * (1.0 - y / h), NU_T_FLOOR), NU_T_FLOOR)
    eps = config.constants.C_mu * k ** 2 / nu_t
    return FlowState(U=U, V=np.zeros((grid.ny + 1, grid.nx)), k=k, eps=eps,
                     P=np.zeros((grid.ny, grid.nx)), time=time)


def still_water_state(grid: Grid, time: float = 0.0) -> FlowState:
    """Water at rest: U = V = 0 and a vanishing turbulence (k and nu_t at the floors of
    ``cfd.kepsilon``)."""
    shape = (grid.ny, grid.nx)
    k = np.full(shape, K_FLOOR)
    eps = KEpsilonConstants().C_mu * k ** 2 / NU_T_FLOOR
    return FlowState(U=np.zeros(shape), V=np.zeros((grid.ny + 1, grid.nx)), k=k, eps=eps,
                     P=np.zeros(shape), time=time)


class LogLawFlow:
    """A steady imposed flow with the interface of ``FlowModel`` used by the coupler.

    Parameters
    ----------
    grid, config
        As for ``FlowModel``.
    still : bool
        Impose water at rest instead of the log law (settling tests).
    """

    def __init__(self, grid: Grid, config: FlowConfig, still: bool = False) -> None:
        if not math.isclose(grid.depth, config.depth, rel_tol=1e-12):
            raise ValueError(f"grid.depth = {grid.depth!r} must equal config.depth = {config.depth!r}")
        self.grid = grid
        self.config = config
        self.still = still
        self._state = still_water_state(grid) if still else log_law_state(grid, config)

    @property
    def state(self) -> FlowState:
        return self._state

    def eddy_viscosity(self) -> np.ndarray:
        s, c = self._state, self.config.constants
        return c.C_mu * s.k ** 2 / s.eps

    def wall_shear_velocity(self, U1: np.ndarray) -> np.ndarray:
        u_star = 0.0 if self.still else self.config.shear_velocity
        return np.full_like(np.asarray(U1, dtype=float), u_star)

    def bed_shear_velocity(self) -> np.ndarray:
        """``wall_shear_velocity`` of the current state's first-cell velocity [m/s]
        (``FlowModel.bed_shear_velocity``)."""
        return self.wall_shear_velocity(self._state.U[0])

    def advance(self, dt: float, sources: Sources | None = None) -> FlowState:
        """Move the clock by ``dt``; the imposed flow does not feel the sources."""
        s = self._state
        self._state = FlowState(U=s.U, V=s.V, k=s.k, eps=s.eps, P=s.P, time=s.time + dt, adopt=True)
        return self._state

    def state_dict(self) -> dict:
        return self._state.to_dict()

    def load_state_dict(self, data: dict) -> None:
        self._state = FlowState.from_dict(data)
