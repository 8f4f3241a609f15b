"""The k-epsilon closure with particle terms: pure kernels.

Standard k-epsilon model (Launder & Spalding 1974) with the buoyancy and
particle terms of DESIGN section 3:

    nu_t = C_mu k^2 / eps
    Dk/Dt   = div((nu + nu_t/sigma_k) grad k)   + P_k + G - eps + S_k
    Deps/Dt = div((nu + nu_t/sigma_eps) grad eps) + (eps/k)(C_1eps P_k + C_3eps G - C_2eps eps)
              + (eps/k) S_k
    P_k = nu_t [2 (dU/dx)^2 + 2 (dV/dy)^2 + (dU/dy + dV/dx)^2]
    G   = ((sigma - rho)/rho) g cos(theta) (nu_t/S_c) dC/dy

G < 0 where C decreases upward (stable stratification destroys turbulence).

Misprints of the reference paper, NOT followed here (DESIGN section 3): its
P_k prints (dU/dx + dV/dy)^2 (which is zero by continuity) where the shear
term (dU/dy + dV/dx)^2 belongs; its eps equation swaps the labels C_2eps and
C_3eps (the destruction coefficient is C_2eps = 1.92); its appendix force
equations square the relative velocity once too often and print cos for sin.

The source terms are split for a positive implicit step (Patankar 1980,
section 7.2): positive parts are explicit, negative parts are written as
(S/phi_old) phi_new, which only adds to the diagonal, so k and eps stay
positive for any time step.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from cfd.config import FlowConfig, KEpsilonConstants
from cfd.grid import Grid
from cfd.operators import centre_spacing, log_mean_interior_y_faces, shift_x, to_x_faces

# Floors that keep the closure finite where the turbulence vanishes (inside a deposit, at
# rest): one set for the solver and the imposed flows of cfd.loglaw.
K_FLOOR = 1e-10  # [m2/s2]
EPS_FLOOR = 1e-12  # [m2/s3]
NU_T_FLOOR = 1e-9  # [m2/s]


def eddy_viscosity(k: np.ndarray, eps: np.ndarray, constants: KEpsilonConstants) -> np.ndarray:
    """Eddy viscosity nu_t = C_mu k^2/eps [m2/s]."""
    return constants.C_mu * k * k / eps


def shear_stress_at_corners(grid: Grid, U: np.ndarray, V: np.ndarray, gamma: np.ndarray,
                            wall_stress: np.ndarray) -> np.ndarray:
    """Shear stress Gamma (dU/dy + dV/dx) at the corners (x-face i, y-face j) [m2/s2], shape (ny + 1, nx).

    The stress of the momentum equation: at the interior corners the
    logarithmic mean of the x-face diffusivities (:func:`cfd.operators.log_mean`)
    times the difference quotients; at the bottom the wall stress of the wall
    function; 0 at the lid (dU/dy = 0, V = 0).

    Parameters
    ----------
    grid : Grid
    U, V : numpy.ndarray
        Staggered velocities, shapes (ny, nx) and (ny + 1, nx).
    gamma : numpy.ndarray
        Diffusivity nu + nu_t at the cells [m2/s], shape (ny, nx).
    wall_stress : numpy.ndarray
        tau_w/rho = u*|u*| at the bottom, shape (nx,) [m2/s2].
    """
    ny, nx = U.shape
    tau = np.zeros((ny + 1, nx))
    dvdx = (V[1:-1] - shift_x(V[1:-1], -1)) / grid.dx
    tau[1:-1] = log_mean_interior_y_faces(to_x_faces(gamma)) * ((U[1:] - U[:-1]) / centre_spacing(grid) + dvdx)
    tau[0] = wall_stress
    return tau


def strain_rate_squared(grid: Grid, U: np.ndarray, V: np.ndarray, gamma: np.ndarray,
                        wall_stress: np.ndarray) -> np.ndarray:
    """2 (dU/dx)^2 + 2 (dV/dy)^2 + (dU/dy + dV/dx)^2 at the cells [1/s2], shape (ny, nx).

    The shear rate at the mid-height of a cell, on its two x-faces, is the
    mean of the corner stresses below and above (:func:`shear_stress_at_corners`)
    divided by the diffusivity there,

        S_c = (tau_s + tau_n) / (2 Gamma_c),

    and its square is averaged over the two x-faces. The centre lies midway
    between its faces, so the mean is the linear interpolation of the stress:
    S_c is exact wherever the stress is linear across the cell, whatever the
    profile of Gamma, as in steady uniform flow, tau = u*^2 (1 - y/h). In a
    log layer it gives P_k = eps at the cell centre, the equilibrium of the
    k equation. Where Gamma varies smoothly, S_c tends to the centred mean of
    the two corner rates (second order). The average of the squared corner
    rates it replaces is not exact for a log profile next to the wall: on a
    uniform grid the corner rates of the second cell are ln(3)/(2 y_1) and
    ln(5/3)/(2 y_1) (times u*/kappa) against 1/(3 y_1) at its centre, and their
    mean square puts P_k there 65 % high.
    """
    dudx = (shift_x(U, 1) - U) / grid.dx
    dvdy = (V[1:] - V[:-1]) / grid.dy[:, None]
    tau = shear_stress_at_corners(grid, U, V, gamma, wall_stress)
    rate = 0.5 * (tau[1:] + tau[:-1]) / to_x_faces(gamma)  # at the x-faces, mid-height of the cells
    rate2 = rate * rate
    return 2.0 * dudx**2 + 2.0 * dvdy**2 + 0.5 * (rate2 + shift_x(rate2, 1))


def shear_production(grid: Grid, U: np.ndarray, V: np.ndarray, nu_t: np.ndarray, viscosity: float,
                     wall_stress: np.ndarray) -> np.ndarray:
    """Shear production P_k = nu_t [2 U_x^2 + 2 V_y^2 + (U_y + V_x)^2] [m2/s3], shape (ny, nx).

    The shear rate is that of the stress Gamma (U_y + V_x), Gamma = nu + nu_t,
    at the cell centre (:func:`strain_rate_squared`).
    """
    return nu_t * strain_rate_squared(grid, U, V, viscosity + nu_t, wall_stress)


def concentration_gradient(grid: Grid, C: np.ndarray) -> np.ndarray:
    """dC/dy at the cell centres [1/m]: second order inside (the three-point formula of
    ``numpy.gradient`` on uneven spacing), first-order one-sided at the ends."""
    below, centre, above, h = concentration_gradient_coefficients(grid)
    out = np.empty_like(C, dtype=float)
    out[1:-1] = below * C[:-2] + centre * C[1:-1] + above * C[2:]
    out[0] = (C[1] - C[0]) / h[0]
    out[-1] = (C[-1] - C[-2]) / h[-1]
    return out


@lru_cache(maxsize=16)
def concentration_gradient_coefficients(grid: Grid) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The weights (below, centre, above) of :func:`concentration_gradient` inside and the
    centre spacings h of its ends (cached per grid)."""
    h = np.diff(grid.y_centres)
    h1, h2 = h[:-1, None], h[1:, None]
    return -h2 / (h1 * (h1 + h2)), (h2 - h1) / (h1 * h2), h1 / (h2 * (h1 + h2)), h


def buoyant_production(grid: Grid, C: np.ndarray, nu_t: np.ndarray, config: FlowConfig) -> np.ndarray:
    """Buoyant production G = ((sigma - rho)/rho) g cos(theta) (nu_t/S_c) dC/dy [m2/s3].

    Negative where C decreases upward.
    """
    return (config.relative_density * config.gravity * config.cos_theta
            * nu_t / config.constants.S_c * concentration_gradient(grid, C))


def turbulence_source_split(k: np.ndarray, eps: np.ndarray, P_k: np.ndarray, G: np.ndarray,
                            S_k: np.ndarray, constants: KEpsilonConstants
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Positive-preserving split of the k and eps source terms.

    Returns ``(k_explicit, k_implicit, eps_explicit, eps_implicit)`` such that
    the source of k is ``k_explicit - k_implicit * k_new`` and that of eps is
    ``eps_explicit - eps_implicit * eps_new``, with all four arrays >= 0:

    - k:   P_k + G+ + S_k+  -  (eps + G- + S_k-)/k * k_new
    - eps: (eps/k)(C1 P_k + C3 G+ + S_k+)  -  (C2 eps + C3 G- + S_k-)/k * eps_new

    where X+ = max(X, 0), X- = max(-X, 0), all other factors at the old time.
    """
    g_pos, g_neg = np.maximum(G, 0.0), np.maximum(-G, 0.0)
    s_pos, s_neg = np.maximum(S_k, 0.0), np.maximum(-S_k, 0.0)
    inv_k = 1.0 / k
    k_explicit = P_k + g_pos + s_pos
    k_implicit = (eps + g_neg + s_neg) * inv_k
    eps_explicit = eps * inv_k * (constants.C1 * P_k + constants.C3 * g_pos + s_pos)
    eps_implicit = (constants.C2 * eps + constants.C3 * g_neg + s_neg) * inv_k
    return k_explicit, k_implicit, eps_explicit, eps_implicit
