"""Diagnostics of a flow state: stresses, profiles, shear velocity, depth mean, kappa diagnostic.

- Reynolds stress -<uv> = nu_t dU/dy, viscous stress nu dU/dy, on the interior
  y-faces (and the wall value u*|u*| of the wall function at the bed).
- Momentum balance of uniform clear-water flow: total stress
  -<uv> + nu dU/dy = u*^2 (1 - y/h), u* = sqrt(g h i_b).
- Rough-bed log law U/u* = (1/kappa) ln(30 y/k_s); depth mean
  U_m/u* = (1/kappa)(ln(30 h/k_s) - 1) (Nezu & Nakagawa 1993).
- Depth-mean velocity of a flow (the one the run summary, ``bedload verify`` and the
  report show): midpoint rule over the water column above the bed level y = 0, the
  rough wall's first cell counted with the wall function's log law.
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
    """Depth- and x-averaged velocity U_m of the water column above the bed level y = 0 [m/s].

    The one depth mean of the program: the run summary, ``bedload verify`` and the report
    all call it. Midpoint rule over the cells whose centre lies above y = 0 (on an erodible
    bed the fluid domain reaches below the bed level into the deposit; those cells are not
    part of the water column), divided by the height of those cells. With ``config`` of a
    rough-wall bed, the first cell [0, d_1] contributes the integral of the wall function's
    log law U = (u*/kappa) ln(30 y/k_s), d_1 U_m(d_1) with :func:`log_law_depth_mean`
    = (u*/kappa) d_1 (ln(30 d_1/k_s) - 1), instead of U_1 d_1: the wall function defines U
    there, and the log-law mean (u*/kappa)(ln(30 h/k_s) - 1) integrates the same law from
    y = 0 (on a uniform grid the midpoint value U_1 exceeds the cell mean by
    (u*/kappa)(1 - ln 2)). u* is the x-mean of the wall function's shear velocity.

    Parameters
    ----------
    grid : Grid
    U : numpy.ndarray
        Streamwise velocity (ny, nx) [m/s]: staggered or cell-centred (their x-means agree),
        or an x-mean profile as one column (ny, 1).
    config : FlowConfig, optional
        The flow's settings; without it, the plain midpoint rule.
    """
    above = grid.y_centres > 0.0
    column = x_average(U) * grid.dy
    if config is not None and config.bed is BedCondition.ROUGH_WALL:
        u_star = x_average(bed_shear_velocity(grid, U, config)[None, :])[0]
        d1 = grid.dy[0]
        column[0] = d1 * log_law_depth_mean(u_star, d1, config.roughness, config.constants.kappa)
    return float(np.sum(column[above]) / np.sum(grid.dy[above]))


def kappa_diagnostic_profile(y, reynolds_stress, nu_t, u_star: float, kappa: float = 0.41) -> np.ndarray:
    """Kappa diagnostic of the reference study D = (kappa d/u*)(-<uv>/nu_t)(y/d) (DESIGN section 7).

    The grain size cancels: D = kappa y (-<uv>/nu_t)/u*. Since -<uv>/nu_t = dU/dy,
    D = kappa/kappa_local (see the module docstring): 1 on a log layer of slope 1/kappa,
    0.41/0.3 = 1.37 on one of slope 1/0.3.

    Parameters
    ----------
    y : array_like
        Height above the bed level y = 0 [m].
    reynolds_stress : array_like
        -<uv> [m2/s2] (positive in a boundary layer).
    nu_t : array_like
        Eddy viscosity [m2/s]; where it is not positive D is NaN (undefined, not infinite).
    u_star : float
        Shear velocity [m/s].
    kappa : float
        Von Karman constant that maps to D = 1.
    """
    y = np.asarray(y, dtype=float)
    rs = np.asarray(reynolds_stress, dtype=float)
    nu_t = np.asarray(nu_t, dtype=float)
    positive = nu_t > 0.0
    shear = np.where(positive, rs / np.where(positive, nu_t, 1.0), np.nan)
    return kappa * y * shear / u_star


def kappa_diagnostic(grid: Grid, U: np.ndarray, u_star: float, kappa: float = 0.41) -> np.ndarray:
    """:func:`kappa_diagnostic_profile` of a flow state on the interior y-faces, shape (ny - 1, nx).

    On the faces the solver's -<uv>/nu_t is dU/dy itself (:func:`reynolds_stress` uses the
    face eddy viscosity), so the stress per unit eddy viscosity passed on is the face
    gradient. y is the height above the bed level y = 0.
    """
    dUdy = face_velocity_gradient(grid, U)
    return kappa_diagnostic_profile(grid.y_faces[1:-1, None], dUdy, np.ones_like(dUdy), u_star, kappa)


def log_law_velocity(y, u_star: float, roughness: float, kappa: float = 0.41) -> np.ndarray:
    """Rough-bed log law U = (u*/kappa) ln(30 y/k_s) [m/s] at heights ``y`` above the bed level [m]."""
    return u_star / kappa * np.log(30.0 * np.asarray(y, dtype=float) / roughness)


def log_law_depth_mean(u_star, depth, roughness: float, kappa: float = 0.41):
    """Mean of the rough-bed log law over 0 <= y <= h, U_m = (u*/kappa)(ln(30 h/k_s) - 1) [m/s].

    ``depth`` h [m] (the whole depth, or the height of the wall cell); ``u_star`` [m/s].
    """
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
