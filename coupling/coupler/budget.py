"""The x-momentum budget of the fluid column, accumulated interval by interval.

Depth-integrated and averaged along x, the fluid's x-momentum equation reads

    d/dt int U dy = g sin(theta) H - tau_w/rho + int F_x/(rho (1 - C)) dy,

with H the height of the fluid column (from its bottom to the lid), tau_w/rho = u*|u*| the
rough-wall shear (zero on an erodible bed, whose no-slip bottom lies below the deposit) and
F_x the particle force per unit volume on the fluid. ``ColumnBudget`` sums the wall and
particle terms after every fluid step of a window and compares their means with the body
force and the tendency of the window.
"""

from __future__ import annotations

import numpy as np

from cfd.diagnostics import cell_velocity


class ColumnBudget:
    """Time-mean terms of the depth-integrated x-momentum equation over a window [m2/s2].

    Parameters
    ----------
    grid : cfd.grid.Grid
    flow : the fluid model (``state``, ``wall_shear_velocity``)
    body_force : g sin(theta) H, the body force per unit bed area and density [m2/s2]
    rough_wall : whether the bed is a rough wall (the wall shear counts)

    Attributes
    ----------
    window : dict or None
        The sums of the current window: ``n`` (fluid steps), ``wall``, ``particles`` (sums of
        the terms), ``start`` (column momentum at the start [m2/s]), ``t0`` (its time [s]);
        None until a window starts.
    """

    def __init__(self, grid, flow, body_force: float, rough_wall: bool):
        self.grid = grid
        self.flow = flow
        self.body_force = body_force
        self.rough_wall = rough_wall
        self.window: dict | None = None

    def column_momentum(self) -> float:
        """x- and depth-integrated U per unit bed area, averaged along x [m2/s]."""
        return float(np.sum(self.flow.state.U.mean(axis=1) * self.grid.dy))

    def reset(self, time: float) -> None:
        """Start a new window at ``time`` [s]."""
        self.window = {"n": 0, "wall": 0.0, "particles": 0.0, "start": self.column_momentum(), "t0": time}

    def accumulate(self, sources, density: float, time: float) -> None:
        """Add the terms of the fluid step just taken with ``sources`` (a window starts at
        ``time`` if none has)."""
        if self.window is None:
            self.reset(time)
        b = self.window
        if self.rough_wall:
            U1 = cell_velocity(self.flow.state.U, self.flow.state.V)[0][0]
            u_star = self.flow.wall_shear_velocity(U1)
            b["wall"] += float(np.mean(u_star * np.abs(u_star)))
        b["particles"] += float(np.sum((sources.F_x / (density * (1.0 - sources.C))).mean(axis=1) * self.grid.dy))
        b["n"] += 1

    def terms(self, time: float) -> dict | None:
        """The budget of the window up to ``time`` [s]: each term and the residual relative to
        the body force (None before a window has started)."""
        b = self.window
        if b is None:
            return None
        n = max(b["n"], 1)
        body = self.body_force
        wall = b["wall"] / n
        particles = b["particles"] / n
        elapsed = time - b["t0"]
        tendency = (self.column_momentum() - b["start"]) / elapsed if elapsed > 0 else 0.0
        return {"body": body, "wall": wall, "particles": particles, "tendency": tendency,
                "steady_residual": (body - wall + particles) / body,
                "residual": (body - wall + particles - tendency) / body, "intervals": b["n"]}
