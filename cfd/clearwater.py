"""Steady uniform clear-water flow over a fixed rough bed, as plain data for the CLI.

Solves the 1DV (or x-uniform 2-D) k-epsilon model of :mod:`cfd.solver` to a
steady state with no particle sources and reports the wall-function shear
velocity, the depth-mean velocity and x-averaged profiles. The reference
values of the rough-bed log law (Nezu & Nakagawa 1993) are
u* = sqrt(g h i_b) and U_m = (u*/kappa)(ln(30 h/k_s) - 1).
"""

from __future__ import annotations

import logging

from cfd import diagnostics
from cfd.config import FlowConfig
from cfd.grid import Grid
from cfd.solver import FlowModel

logger = logging.getLogger(__name__)


def clearwater_json(slope: float, depth: float, ks: float = 0.005, nx: int = 1, ny: int = 32,
                    stretching: float = 1.0, surface: str = "damped", tol: float = 1e-7) -> dict:
    """Steady clear-water flow as a JSON-ready dict (SI units).

    Parameters
    ----------
    slope : float
        Bed slope i_b = sin(theta) [-].
    depth : float
        Water depth h [m].
    ks : float
        Equivalent roughness k_s [m].
    nx, ny : int
        Grid cells along x (period 10 h) and y.
    stretching : float
        Cell height ratio of the grid (1 = uniform); the first cell centre
        must stay above k_s/30.
    surface : str
        ``"damped"`` or ``"symmetry"`` lid condition.
    tol : float
        Steady-state tolerance of :meth:`FlowModel.solve_steady`.

    Returns
    -------
    dict
        ``{"u_star", "u_star_theory", "U_mean", "U_mean_log_law", "profile":
        {"y", "U", "k", "eps", "nu_t", "reynolds_stress"}}``, floats and lists
        of floats along y at the cell centres, x-averaged.
    """
    grid = Grid(length_x=10.0 * depth, nx=nx, depth=depth, ny=ny, stretching=stretching)
    config = FlowConfig(slope=slope, depth=depth, roughness=ks, surface=surface)
    model = FlowModel(grid, config)
    state = model.solve_steady(tol=tol)
    prof = diagnostics.profiles(grid, config, state)
    u_star = float(diagnostics.x_average(diagnostics.bed_shear_velocity(grid, state.U, config)[None, :])[0])
    kappa = config.constants.kappa
    return {
        "u_star": u_star,
        "u_star_theory": config.shear_velocity,
        "U_mean": diagnostics.depth_mean_velocity(grid, state.U, config),
        "U_mean_log_law": float(diagnostics.log_law_depth_mean(config.shear_velocity, depth, ks, kappa)),
        "profile": {name: [float(v) for v in values] for name, values in prof.items()},
    }
