"""Finite-volume operators on the staggered periodic-x grid (layout in :mod:`cfd.state`).

Pure functions ``(grid, arrays) -> arrays``. x is periodic, so shifts along
x are ``numpy.roll``; with nx = 1 every x-difference is exactly zero, which is
what makes the nx = 1 model the 1DV model.

- Divergence at the cells: (U[i+1] - U[i])/dx + (V[j+1] - V[j])/dy_j.
- Advection in conservative form with first-order upwind (donor-cell)
  values, d(u phi)/dx + d(v phi)/dy; it keeps a positive scalar positive when
  the explicit step respects the CFL limit.
"""

from __future__ import annotations

import numpy as np

from cfd.grid import Grid


def shift_x(a: np.ndarray, offset: int) -> np.ndarray:
    """``a`` at index i + offset along x (periodic), i.e. ``a[:, i + offset]``.

    With one column (nx = 1) that is ``a`` itself, returned as it is: read the
    result, do not write to it.
    """
    if a.shape[1] == 1:
        return a
    return np.roll(a, -offset, axis=1)


def to_x_faces(cells: np.ndarray) -> np.ndarray:
    """Average of the two cells either side of each x-face, shape (ny, nx)."""
    return 0.5 * (cells + shift_x(cells, -1))


def to_interior_y_faces(cells: np.ndarray) -> np.ndarray:
    """Average of the two cells either side of each interior y-face, shape (ny - 1, nx)."""
    return 0.5 * (cells[1:] + cells[:-1])


def centre_spacing(grid: Grid) -> np.ndarray:
    """Distances between neighbouring cell centres, shape (ny - 1, 1) [m] (read-only, cached)."""
    return grid.centre_spacing


def divergence(grid: Grid, U: np.ndarray, V: np.ndarray) -> np.ndarray:
    """Divergence dU/dx + dV/dy of the staggered velocity at the cells [1/s], shape (ny, nx)."""
    return (shift_x(U, 1) - U) / grid.dx + (V[1:] - V[:-1]) / grid.dy[:, None]


def upwind_advection_cells(grid: Grid, U: np.ndarray, V: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Upwind d(U phi)/dx + d(V phi)/dy of a cell scalar ``phi``, shape (ny, nx).

    Fluxes through the x-faces use U there, fluxes through the y-faces use V
    there; V = 0 at the bottom and the lid closes the column.
    """
    phi_west = shift_x(phi, -1)
    flux_x = np.where(U > 0.0, U * phi_west, U * phi)
    flux_y = np.zeros_like(V)
    Vi = V[1:-1]
    flux_y[1:-1] = np.where(Vi > 0.0, Vi * phi[:-1], Vi * phi[1:])
    return (shift_x(flux_x, 1) - flux_x) / grid.dx + (flux_y[1:] - flux_y[:-1]) / grid.dy[:, None]


def upwind_advection_u(grid: Grid, U: np.ndarray, V: np.ndarray) -> np.ndarray:
    """Upwind d(UU)/dx + d(VU)/dy at the x-faces, shape (ny, nx).

    The control volume of ``U[j, i]`` spans the centres of cells i - 1 and i;
    its east face is the centre of cell i, its north face the corner
    (x-face i, y-face j + 1).
    """
    u_east = 0.5 * (U + shift_x(U, 1))
    flux_x = np.where(u_east > 0.0, u_east * U, u_east * shift_x(U, 1))  # at centre i
    v_corner = 0.5 * (V + shift_x(V, -1))  # (ny + 1, nx), at x-face i, y-face j
    flux_y = np.zeros_like(V)
    vc = v_corner[1:-1]
    flux_y[1:-1] = np.where(vc > 0.0, vc * U[:-1], vc * U[1:])
    return (flux_x - shift_x(flux_x, -1)) / grid.dx + (flux_y[1:] - flux_y[:-1]) / grid.dy[:, None]


def upwind_advection_v(grid: Grid, U: np.ndarray, V: np.ndarray) -> np.ndarray:
    """Upwind d(UV)/dx + d(VV)/dy at the interior y-faces, shape (ny - 1, nx).

    The control volume of ``V[j, i]`` spans the centres of cells j - 1 and j;
    its x-faces are the corners (x-face i, y-face j) and (x-face i + 1, y-face j).
    """
    yc = grid.y_centres[:, None]
    yf = grid.y_faces[1:-1, None]
    w = (yf - yc[:-1]) / (yc[1:] - yc[:-1])
    u_corner = (1.0 - w) * U[:-1] + w * U[1:]  # (ny - 1, nx) at x-face i, y-face j
    Vi = V[1:-1]
    flux_x = np.where(u_corner > 0.0, u_corner * shift_x(Vi, -1), u_corner * Vi)
    v_centre = 0.5 * (V[1:] + V[:-1])  # (ny, nx) at the cell centres
    flux_y = np.where(v_centre > 0.0, v_centre * V[:-1], v_centre * V[1:])
    dyc = centre_spacing(grid)
    return (shift_x(flux_x, 1) - flux_x) / grid.dx + (flux_y[1:] - flux_y[:-1]) / dyc


def log_mean(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Logarithmic mean (b - a)/ln(b/a) of positive arrays (the arithmetic mean where a ~ b).

    It is the exact face diffusivity between two cell centres when the
    diffusivity varies linearly between them: the flux D_f (phi_b - phi_a)/dy
    then equals the steady flux through the gap. Next to a wall, where
    nu_t = kappa u* y, it makes the discrete velocity jump between the first
    cells the log-law jump (u*/kappa) ln(y_b/y_a) instead of the
    (u*/kappa) dy/y_face of the arithmetic mean (10 % short at the first face
    of a uniform grid).
    """
    ratio = b / a
    close = np.abs(ratio - 1.0) < 1e-6
    safe = np.where(close, 2.0, ratio)
    return np.where(close, 0.5 * (a + b), (b - a) / np.log(safe))


def log_mean_interior_y_faces(cells: np.ndarray) -> np.ndarray:
    """Logarithmic mean of the two cells either side of each interior y-face, shape (ny - 1, nx)."""
    return log_mean(cells[:-1], cells[1:])


def power_law_gradient_weight(heights: np.ndarray, face_heights: np.ndarray, phi: np.ndarray,
                              bounds: tuple[float, float] = (0.2, 5.0)) -> np.ndarray:
    """Ratio of the power-law to the linear gradient of a positive cell field at the interior y-faces.

    Between two centres at heights y_a, y_b above the wall, phi is
    reconstructed as c y^n through phi_a and phi_b; its gradient at the face
    height y_f is n phi(y_f)/y_f. Multiplying the linear gradient
    (phi_b - phi_a)/(y_b - y_a) by the returned weight gives that gradient,
    which is exact for eps = u*^3/(kappa y) of the log layer (the linear one
    overestimates the eps flux out of the wall cell by a third on a uniform
    grid). The weight tends to 1 where phi varies slowly and is clipped to
    ``bounds`` against extreme local ratios.

    Parameters
    ----------
    heights : numpy.ndarray
        Cell-centre heights above the wall [m], shape (ny, 1), > 0.
    face_heights : numpy.ndarray
        Interior face heights above the wall [m], shape (ny - 1, 1).
    phi : numpy.ndarray
        Positive cell field, shape (ny, nx).
    """
    a, b = phi[:-1], phi[1:]
    ya, yb = heights[:-1], heights[1:]
    log_y = np.log(yb / ya)
    n = np.log(b / a) / log_y
    flat = np.abs(n) < 1e-8
    linear = np.where(flat, 1.0, (b - a) / (yb - ya))
    power = n * a * (face_heights / ya) ** n / face_heights
    weight = np.where(flat, (yb - ya) / (face_heights * log_y), power / linear)
    return np.clip(weight, *bounds)


def inverse_square_cell_mean_ratio(lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Cell mean over centre value of a field ~ 1/y^2: y_c^2/(y_s y_n), y_c = (y_s + y_n)/2.

    A cell between the heights y_s > 0 and y_n above the wall holds the mean
    (1/dy) int 1/y^2 dy = 1/(y_s y_n) of 1/y^2, against 1/y_c^2 at its centre.
    The sources of the eps equation, (eps/k)(C_1eps P_k - C_2eps eps), go
    as 1/y^2 in a log layer (k uniform, eps and P_k ~ 1/y), while the
    exact face fluxes of its diffusion term (power-law gradient, face nu_t)
    give the cell mean of that term; the centre values times this ratio are
    the cell mean of the sources, so that the discrete eps equation is the
    cell mean of the continuous one there. The ratio is 9/8 in the second
    cell of a uniform grid, 25/24 in the third, and 1 + dy^2/(4 y_s y_n) -> 1
    away from the wall (second order for any smooth source).

    Parameters
    ----------
    lower, upper : numpy.ndarray
        Heights above the wall of the lower and upper faces of the cells [m], lower > 0.
    """
    centre = 0.5 * (lower + upper)
    return centre * centre / (lower * upper)
