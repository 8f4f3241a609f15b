"""The cell-centred fluid fields the grains are given, computed once per flow state."""

from __future__ import annotations

import numpy as np

from cfd.diagnostics import cell_velocity, centre_velocity_gradient

from coupling.kernels.exchange import stack_fields


class FluidFieldCache:
    """U, V, k, eps, nu_t, dU/dy at the cell centres of the current flow, and C.

    Computed once per flow state (and concentration field): the coupler asks right after the
    fluid step (in the overlap with the DEM), the next interval's interpolation only reads them.

    Parameters
    ----------
    grid : cfd.grid.Grid
    flow : the fluid model (``state``, ``eddy_viscosity``, ``wall_shear_velocity``)
    kappa : von Karman constant [-]
    rough_wall : whether dU/dy at the first centre comes from the wall function
    """

    def __init__(self, grid, flow, kappa: float, rough_wall: bool):
        self.grid = grid
        self.flow = flow
        self.kappa = kappa
        self.rough_wall = rough_wall
        self._key = None
        self._value = None

    def get(self, concentration: np.ndarray) -> tuple[dict, list[str], np.ndarray]:
        """The fields, their names and their stack (m, ny * nx; read-only)."""
        s = self.flow.state
        if self._key is not None and self._key[0] is s and self._key[1] is concentration:
            return self._value
        fields = self._compute(s, concentration)
        names, stack = stack_fields(self.grid, fields)
        stack.setflags(write=False)
        self._key = (s, concentration)
        self._value = (fields, names, stack)
        return self._value

    def _compute(self, s, concentration) -> dict[str, np.ndarray]:
        U_c, V_c = cell_velocity(s.U, s.V)
        nu_t = self.flow.eddy_viscosity()
        u_star = self.flow.wall_shear_velocity(U_c[0]) if self.rough_wall else None
        dUdy = centre_velocity_gradient(self.grid, U_c, u_star, self.kappa)
        return {"U": U_c, "V": V_c, "k": s.k, "eps": s.eps, "nu_t": nu_t, "dUdy": dUdy, "C": concentration}
