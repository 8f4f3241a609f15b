"""The x-momentum budget of the fluid column, accumulated interval by interval.

Depth-integrated and averaged along x, the volume-averaged x-momentum equation of the
fluid (DESIGN 3) reads

    d/dt int alpha U dy = g sin(theta) int alpha dy - alpha_1 tau_w/rho + int f_x/rho dy,

with alpha = 1 - C the fluid fraction, alpha_1 its value at the wall, tau_w/rho the shear
of the bottom wall (the rough-wall function over a fixed bed; on an erodible bed the
smooth-wall function of the no-slip bottom below the deposit, small where the deposit's drag
holds the fluid but not zero) and f_x the particle force per unit mixture volume on the
fluid, as the fluid equation applied it (``cfd.state.AppliedExchange``). The wall term is
the stress as the fluid step applied it, semi-implicitly: tau_w/rho = c(U_1^old) U_1^new,
c = u*^2/|U_1| of the old first-cell velocity (``cfd.boundary.wall_drag_coefficient``).
``ColumnBudget`` sums the body, wall and particle terms after every fluid step of a window
and compares their means with the tendency of the window, summed step by step as
int alpha (U_new - U_old) dy with the alpha of each step: the fluid equation's inertia
alpha dU/dt, with C frozen over a step (the change of int alpha U between two steps also
holds U d alpha, which no term balances).

Two closures, both relative to the body force: ``residual`` (body - wall + particles -
tendency)/body, the discrete conservation of the fluid equation (round-off plus the
cell-face interpolation of alpha), and ``steady_residual`` (body - wall + particles)/body,
the steady budget of the column: body force = wall stress + particle drag. In a
statistically steady window it is the window's tendency over the body force, zero up to
the sampling error; the same holds on an erodible bed in a two-way run, where the particle
term carries nearly all of the body force.
"""

from __future__ import annotations

import numpy as np

from cfd.boundary import wall_drag_coefficient
from cfd.operators import to_x_faces
from coupling.kernels import native


class ColumnBudget:
    """Time-mean terms of the depth-integrated x-momentum equation over a window [m2/s2].

    Parameters
    ----------
    grid : cfd.grid.Grid
    flow : the fluid model (``state``, ``wall_shear_velocity``)
    body_acceleration : g sin(theta) [m/s2]

    Attributes
    ----------
    window : dict or None
        The sums of the current window: ``n`` (fluid steps), ``body``, ``wall``,
        ``particles`` (sums of the terms), ``start`` (the sum of the steps' int alpha dU dy
        [m2/s], 0 at the start), ``t0`` (its time [s]); None until a window starts.
    """

    def __init__(self, grid, flow, body_acceleration: float):
        self.grid = grid
        self.flow = flow
        self.body_acceleration = body_acceleration
        self.window: dict | None = None
        self.follow(flow.state)

    def follow(self, state) -> None:
        """Take ``state`` as the flow state the next fluid step starts from (its U is the old
        velocity of the step's tendency and wall stress; a state's arrays never change)."""
        self.previous_state = state

    def reset(self, time: float) -> None:
        """Start a new window at ``time`` [s]."""
        self.window = {"n": 0, "body": 0.0, "wall": 0.0, "particles": 0.0, "start": 0.0, "t0": time}
        self.follow(self.flow.state)

    def accumulate(self, applied, concentration: np.ndarray, density: float, time: float,
                   wall_drag: tuple | None = None) -> None:
        """Add the terms of the fluid step just taken: ``applied`` the particle force it
        applied (``cfd.state.AppliedExchange``, None in one-way runs), ``concentration`` the
        solid fraction of the step (a window starts at ``time`` if none has).

        ``wall_drag``: ``(state, c)``, the wall drag coefficient c the step took from the state
        it started from (``FlowModel.momentum_terms``, kept per state), when the caller has
        it; used if that state is the one this budget last followed, else c is computed from
        the old first-cell velocity, as the fluid computes it.
        """
        if self.window is None:
            self.reset(time)
        b = self.window
        U = self.flow.state.U
        # the wall stress of the step: c(U_1 old) U_1 new at the x-faces, as the fluid applied it
        if wall_drag is not None and wall_drag[0] is self.previous_state:
            c_wall = wall_drag[1]
        else:
            U1_old = self.previous_state.U[0]
            c_wall = wall_drag_coefficient(U1_old, self.flow.wall_shear_velocity(U1_old))
        force_x = None if applied is None else applied.force_x
        if native.enabled:  # the same sums compiled (`coupling.kernels.native`)
            start, body, wall, particles = native.column_budget(concentration, U, self.previous_state.U,
                                                                self.grid.dy, force_x, density, c_wall)
        else:
            start, body, wall, particles = self._sums(concentration, U, force_x, density, c_wall)
        b["start"] += start
        b["body"] += self.body_acceleration * body
        b["wall"] += wall
        self.follow(self.flow.state)
        if applied is not None:
            b["particles"] += particles
        b["n"] += 1

    def _sums(self, concentration: np.ndarray, U: np.ndarray, force_x: np.ndarray | None, density: float,
              c_wall: np.ndarray) -> tuple:
        """int alpha (U - U_old) dy, int alpha dy, the x-mean of the wall stress alpha_1 c U_1
        and int f_x/rho dy (None without ``force_x``) of the step."""
        fraction = 1.0 - np.asarray(concentration)
        # alpha at the x-faces; on one column the mean 0.5 (a + a) of a cell and itself is a, to the bit
        fraction_u = fraction if self.grid.nx == 1 else to_x_faces(fraction)
        dy = self.grid.dy
        start = float((_x_mean(fraction_u * (U - self.previous_state.U)) * dy).sum())
        body = float((_x_mean(fraction) * dy).sum())
        wall = fraction_u[0] * c_wall * U[0]
        wall = float(np.add.reduce(wall) / wall.size)  # np.mean(wall), as numpy computes it
        particles = None if force_x is None else float((_x_mean(force_x / density) * dy).sum())
        return start, body, wall, particles

    def terms(self, time: float) -> dict | None:
        """The budget of the window up to ``time`` [s]: each term and the residual relative to
        the body force (None before a window has started)."""
        b = self.window
        if b is None:
            return None
        n = max(b["n"], 1)
        body = b["body"] / n if b["n"] else self.body_acceleration * float(np.sum(self.grid.dy))
        wall = b["wall"] / n
        particles = b["particles"] / n
        elapsed = time - b["t0"]
        tendency = b["start"] / elapsed if elapsed > 0 else 0.0
        return {"body": body, "wall": wall, "particles": particles, "tendency": tendency,
                "steady_residual": (body - wall + particles) / body,
                "residual": (body - wall + particles - tendency) / body, "intervals": b["n"]}


def _x_mean(cells: np.ndarray) -> np.ndarray:
    """``cells.mean(axis=1)`` as numpy computes it, the sum along x over nx (without the
    Python layer of ``ndarray.mean``: the budget takes four means per fluid step)."""
    return np.add.reduce(cells, axis=1) / cells.shape[1]
