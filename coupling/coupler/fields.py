"""The cell-centred fluid fields the grains are given, computed once per flow state."""

from __future__ import annotations

import numpy as np

from cfd.boundary import wall_velocity_gradient
from cfd.diagnostics import cell_velocity
from coupling.kernels import native

#: The fields, in the order of their stack.
FIELD_NAMES = ("U", "V", "k", "eps", "nu_t", "dUdy", "C")


class CentreGradient:
    """d/dy of cell-centred fields, ``np.gradient(f, grid.y_centres, axis=0)`` as
    ``cfd.diagnostics.centre_velocity_gradient`` takes it: second-order differences inside
    the column, first-order ones at its ends.

    The coefficients of numpy's formula depend on the grid alone; ``np.gradient`` works them
    out (a dozen numpy calls) at every call, and this class once, with numpy's own
    expressions, so that the derivative is the same to the bit (``tests/test_coupler_parts.py``).

    Parameters
    ----------
    y_centres : ndarray, shape (ny,)
        The centres of the cells along y [m] (ny >= 2).
    """

    def __init__(self, y_centres: np.ndarray):
        dx = np.diff(np.asarray(y_centres, dtype=float))
        # numpy's reduction of a uniform spacing to its scalar
        self.uniform = bool((dx == dx[0]).all())
        if self.uniform:
            self.twice_spacing = 2.0 * dx[0]
        else:
            dx1, dx2 = dx[0:-1], dx[1:]
            # out[1:-1] = a f[:-2] + b f[1:-1] + c f[2:], numpy's coefficients
            self.a = (-(dx2) / (dx1 * (dx1 + dx2)))[:, None]
            self.b = ((dx2 - dx1) / (dx1 * dx2))[:, None]
            self.c = (dx1 / (dx2 * (dx1 + dx2)))[:, None]
            self.coefficients = tuple(np.ascontiguousarray(x[:, 0]) for x in (self.a, self.b, self.c))  # for C
        self.first, self.last = dx[0], dx[-1]

    def __call__(self, f: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """df/dy of ``f`` (ny, nx) at the centres [1/m times f's unit], into ``out`` (a new
        array if not given)."""
        if out is None:
            out = np.empty_like(f, dtype=float)
        if self.uniform:
            out[1:-1] = (f[2:] - f[:-2]) / self.twice_spacing
        else:
            out[1:-1] = self.a * f[:-2] + self.b * f[1:-1] + self.c * f[2:]
        out[0] = (f[1] - f[0]) / self.first
        out[-1] = (f[-1] - f[-2]) / self.last
        return out


class FluidFieldCache:
    """U, V, k, eps, nu_t, dU/dy at the cell centres of the current flow, and C.

    Computed once per flow state (and concentration field): the coupler asks right after the
    fluid step (in the overlap with the DEM), the next interval's interpolation only reads them.

    Parameters
    ----------
    grid : cfd.grid.Grid
    flow : the fluid model (``state``, ``eddy_viscosity``, ``wall_shear_velocity``,
        ``bed_shear_velocity``)
    kappa : von Karman constant [-]
    rough_wall : whether dU/dy at the first centre comes from the wall function
    """

    def __init__(self, grid, flow, kappa: float, rough_wall: bool):
        self.grid = grid
        self.flow = flow
        self.kappa = kappa
        self.rough_wall = rough_wall
        self._gradient = CentreGradient(grid.y_centres)
        self._y1 = grid.y_centres[0] - grid.y_bottom
        self._wall_scale = kappa * self._y1  # of wall_velocity_gradient, u*/(kappa y_1)
        self._key = None
        self._value = None

    def get(self, concentration: np.ndarray) -> tuple[dict, list[str], np.ndarray]:
        """The fields, their names and their stack (m, ny * nx; read-only; the fields are
        views of its rows)."""
        s = self.flow.state
        if self._key is not None and self._key[0] is s and self._key[1] is concentration:
            return self._value
        names = list(FIELD_NAMES)
        stack = np.empty((len(names), self.grid.ny * self.grid.nx))
        if native.enabled:  # the same loop compiled (`coupling.kernels.native`)
            self._compute_compiled(s, concentration, stack)
        else:
            self._compute(s, concentration, dict(zip(names, stack.reshape(len(names), self.grid.ny, self.grid.nx))))
        stack.setflags(write=False)
        fields = dict(zip(names, stack.reshape(len(names), self.grid.ny, self.grid.nx)))  # read-only views
        self._key = (s, concentration)
        self._value = (fields, names, stack)
        return self._value

    def _compute(self, s, concentration, out: dict[str, np.ndarray]) -> None:
        """The fields of ``cfd.diagnostics`` into the arrays ``out`` (ny, nx): ``cell_velocity``,
        and ``centre_velocity_gradient`` with the wall function's gradient at the first centre
        of a rough wall."""
        if self.grid.nx == 1:
            # one column: the mean 0.5 (U + U) of a cell's two x-faces is U itself, to the bit;
            # V from its y-faces as cell_velocity takes it, 0.5 (V_j+1 + V_j)
            U_c = s.U
            np.copyto(out["U"], U_c)
            V_c = np.add(s.V[1:], s.V[:-1], out=out["V"])
            V_c *= 0.5
        else:
            U_c, V_c = cell_velocity(s.U, s.V)
            np.copyto(out["U"], U_c)
            np.copyto(out["V"], V_c)
        np.copyto(out["k"], s.k)
        np.copyto(out["eps"], s.eps)
        np.copyto(out["nu_t"], self.flow.eddy_viscosity())
        dUdy = self._gradient(U_c, out=out["dUdy"])
        if self.rough_wall:
            # one column: U_c[0] is the state's U[0], whose u* the flow keeps with the state
            u_star = self.flow.bed_shear_velocity() if self.grid.nx == 1 else self.flow.wall_shear_velocity(U_c[0])
            dUdy[0] = wall_velocity_gradient(np.abs(u_star), self._y1, self.kappa)
        np.copyto(out["C"], concentration)

    def _compute_compiled(self, s, concentration, stack: np.ndarray) -> None:
        """``_compute`` into ``stack`` by ``native.fluid_fields``: the flow's eddy viscosity
        and wall function are its own (U_c[0], the wall function's argument, as
        ``cell_velocity`` takes it)."""
        u_star = None
        if self.rough_wall:  # one column: U_c[0] is U[0] itself, whose u* the flow keeps with the state
            u_star = (self.flow.bed_shear_velocity() if self.grid.nx == 1
                      else self.flow.wall_shear_velocity(cell_velocity(s.U, s.V)[0][0]))
        native.fluid_fields(s.U, s.V, s.k, s.eps, self.flow.eddy_viscosity(), concentration, self._gradient, u_star,
                            self._wall_scale, stack)
