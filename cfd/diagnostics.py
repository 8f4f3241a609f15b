"""Diagnostics of a flow state: stresses, profiles, shear velocity, depth mean, kappa diagnostic.

- Reynolds stress -<uv> = nu_t dU/dy, viscous stress nu dU/dy, on the interior
  y-faces (and the wall value u*|u*| of the wall function at the bed).
- Momentum balance of uniform clear-water flow: total stress
  -<uv> + nu dU/dy = u*^2 (1 - y/h), u* = sqrt(g h i_b).
- Rough-bed log law U/u* = (1/kappa) ln(30 y/k_s); depth mean
  U_m/u* = (1/kappa)(ln(30 h/k_s) - 1) (Nezu & Nakagawa 1993).
- Kappa diagnostic of the reference study (DESIGN section 7):
  D = (kappa d/u*)(-<uv>/nu_t)(y/d). Since -<uv>/nu_t = dU/dy, the grain size
  d cancels and D = kappa y (dU/dy)/u* = kappa/kappa_local, kappa_local =
  u*/(y dU/dy) the slope of the local log law. D = 1 on a log layer of slope
  1/kappa (kappa = 0.41); a layer of slope 1/0.3 gives D = 0.41/0.3 = 1.37.
  Plotted against y/d, with the lines D = 1 (kappa = 0.41) and D = 1.37
  (kappa = 0.3), it shows where the saltation layer changes the profile.
  For the steady clear-water model (case S1) D rises from 1.06 at the first
  face to about 1.22 around y = 0.4 h (the outer-flow nu_t of the standard
  k-epsilon model is below kappa u* y (1 - y/h)) and falls below 1 near the
  lid, where -<uv> -> 0.
"""

from __future__ import annotations

import logging

import numpy as np

from cfd import boundary
from cfd.config import BedCondition, FlowConfig
from cfd.grid import Grid
from cfd.kepsilon import eddy_viscosity
from cfd.operators import centre_spacing, log_mean_interior_y_faces
from cfd.state import FlowState

logger = logging.getLogger(__name__)


def x_average(field: np.ndarray) -> np.ndarray:
    """Mean along x of a (n, nx) field, shape (n,)."""
    return np.mean(field, axis=1)


def cell_velocity(U: np.ndarray, V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Velocities at the cell centres from the staggered U (ny, nx) and V (ny + 1, nx) [m/s]."""
    return 0.5 * (U + np.roll(U, -1, axis=1)), 0.5 * (V[1:] + V[:-1])


def face_velocity_gradient(grid: Grid, U: np.ndarray) -> np.ndarray:
    """dU/dy on the interior y-faces [1/s], shape (ny - 1, nx)."""
    return (U[1:] - U[:-1]) / centre_spacing(grid)


def centre_velocity_gradient(grid: Grid, U_c: np.ndarray, u_star: np.ndarray | None, kappa: float) -> np.ndarray:
    """dU/dy at the cell centres [1/s], shape (ny, nx): second-order differences of the
    cell-centred U_c; at the first centre of a rough wall (``u_star`` given) the wall
    function's log-law gradient u*/(kappa y_1)."""
    dUdy = np.gradient(U_c, grid.y_centres, axis=0)
    if u_star is not None:
        dUdy[0] = boundary.wall_velocity_gradient(np.abs(u_star), grid.y_centres[0] - grid.y_bottom, kappa)
    return dUdy


def face_diffusivity(nu_t: np.ndarray, viscosity: float) -> np.ndarray:
    """Momentum diffusivity nu + nu_t on the interior y-faces as the solver uses it [m2/s].

    The logarithmic mean of the two cells (:func:`cfd.operators.log_mean`), shape (ny - 1, nx).
    """
    return log_mean_interior_y_faces(viscosity + nu_t)


def reynolds_stress(grid: Grid, U: np.ndarray, nu_t: np.ndarray, viscosity: float) -> np.ndarray:
    """Reynolds shear stress -<uv> = nu_t dU/dy on the interior y-faces [m2/s2], shape (ny - 1, nx).

    ``nu_t`` is the cell eddy viscosity; on the faces it is the solver's
    face diffusivity less the viscosity, so that -<uv> + nu dU/dy is exactly
    the discrete total stress.
    """
    return (face_diffusivity(nu_t, viscosity) - viscosity) * face_velocity_gradient(grid, U)


def viscous_stress(grid: Grid, U: np.ndarray, viscosity: float) -> np.ndarray:
    """Viscous shear stress nu dU/dy on the interior y-faces [m2/s2], shape (ny - 1, nx)."""
    return viscosity * face_velocity_gradient(grid, U)


def bed_shear_velocity(grid: Grid, U: np.ndarray, config: FlowConfig) -> np.ndarray:
    """Signed shear velocity of the bed wall function per column [m/s], shape (nx,)."""
    y1 = grid.y_centres[0] - grid.y_bottom
    if config.bed is BedCondition.ROUGH_WALL:
        return boundary.rough_wall_shear_velocity(U[0], y1, config.roughness, config.constants.kappa)
    return boundary.smooth_wall_shear_velocity(U[0], y1, config.viscosity, config.constants.kappa)


def depth_mean_velocity(grid: Grid, U: np.ndarray, config: FlowConfig | None = None) -> float:
    """Depth- and x-averaged velocity U_m over the fluid domain [m/s].

    Midpoint rule over the cells. With ``config`` of a rough-wall bed, the
    first cell [0, 2 y_1] contributes the integral of the wall function's log
    law U = (u*/kappa) ln(30 y/k_s) instead of U_1 times its height: the wall
    function defines U there, and the log-law mean (u*/kappa)(ln(30 h/k_s) - 1)
    integrates the same law from y = 0 (the midpoint value U_1 exceeds the
    cell mean by (u*/kappa)(1 - ln 2)).
    """
    column = x_average(U) * grid.dy
    if config is not None and config.bed is BedCondition.ROUGH_WALL:
        u_star = x_average(bed_shear_velocity(grid, U, config)[None, :])[0]
        d1 = grid.dy[0]
        column[0] = u_star / config.constants.kappa * d1 * (np.log(30.0 * d1 / config.roughness) - 1.0)
    return float(np.sum(column) / (grid.depth - grid.y_bottom))


def kappa_diagnostic(grid: Grid, U: np.ndarray, u_star: float, kappa: float = 0.41) -> np.ndarray:
    """D = (kappa d/u*)(-<uv>/nu_t)(y/d) = kappa y (dU/dy)/u* on the interior y-faces, shape (ny - 1, nx).

    Equals kappa/kappa_local; 1 on a log layer of slope 1/kappa (see the module docstring).
    y is the height above the bed level y = 0.
    """
    y = grid.y_faces[1:-1, None]
    return kappa * y * face_velocity_gradient(grid, U) / u_star


def log_law_velocity(y: np.ndarray, u_star: float, roughness: float, kappa: float = 0.41) -> np.ndarray:
    """Rough-bed log law U = (u*/kappa) ln(30 y/k_s) [m/s]."""
    return u_star / kappa * np.log(30.0 * np.asarray(y) / roughness)


def log_law_depth_mean(u_star: float, depth: float, roughness: float, kappa: float = 0.41) -> float:
    """Depth mean of the rough-bed log law U_m = (u*/kappa)(ln(30 h/k_s) - 1) [m/s]."""
    return u_star / kappa * (np.log(30.0 * depth / roughness) - 1.0)


def profiles(grid: Grid, config: FlowConfig, state: FlowState) -> dict[str, np.ndarray]:
    """x-averaged profiles at the cell centres: y, U, k, eps, nu_t, reynolds_stress.

    The Reynolds stress is interpolated linearly from the faces onto the
    centres, with the wall value u*|u*| at the bed and 0 at the lid.
    """
    nu_t = eddy_viscosity(state.k, state.eps, config.constants)
    u_star = bed_shear_velocity(grid, state.U, config)
    stress_faces = np.empty((grid.ny + 1, grid.nx))
    stress_faces[1:-1] = reynolds_stress(grid, state.U, nu_t, config.viscosity)
    stress_faces[0] = u_star * np.abs(u_star)
    stress_faces[-1] = 0.0
    yf, yc = grid.y_faces, grid.y_centres
    w = ((yc - yf[:-1]) / (yf[1:] - yf[:-1]))[:, None]
    stress_cells = (1.0 - w) * stress_faces[:-1] + w * stress_faces[1:]
    U_cells, _ = cell_velocity(state.U, state.V)
    return {
        "y": yc.copy(),
        "U": x_average(U_cells),
        "k": x_average(state.k),
        "eps": x_average(state.eps),
        "nu_t": x_average(nu_t),
        "reynolds_stress": x_average(stress_cells),
    }
