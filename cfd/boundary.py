"""Wall and surface conditions of the flow model.

Bed, fixed rough bed (rough-wall function; Launder & Spalding 1974, with the
rough-bed log law of Nezu & Nakagawa 1993): at the first cell centre, a
height y_1 above the bed level y = 0,

    U_1 = (u*/kappa) ln(30 y_1/k_s)    defines the local shear velocity u*,
    tau_w = rho u* |u*|,   k_1 = u*^2/sqrt(C_mu),   eps_1 = u*^3/(kappa y_1).

It needs y_1 > k_s/30 (the log law's zero level).

Bed, no-slip bottom of a domain reaching into an erodible deposit: a
smooth-wall function at distance y_1 - y_bottom from the wall, with the
viscous sublayer u*^2 = nu U_1/y_1 for y+ = u* y_1/nu < 11.06 and the smooth
log law U_1 = (u*/kappa) ln(E y+), E = 9.0, above; k_1 and eps_1 as for the
rough wall. In a deposit the particle drag, not this wall, holds the fluid.

Free surface (rigid lid, V = 0, dU/dy = 0, dk/dy = 0) with the free-surface
damping of turbulence (Celik & Rodi 1984; Nezu & Nakagawa 1993): eps takes at
the lid the value

    eps_surf = C_mu^(3/4) k_surf^(3/2) / (kappa * 0.07 h),

k_surf the surface value of k; or, as option, plain symmetry d eps/dy = 0.
"""

from __future__ import annotations

import numpy as np

from cfd.config import KEpsilonConstants

SMOOTH_WALL_E = 9.0
SUBLAYER_Y_PLUS = 11.06
SURFACE_LENGTH_FRACTION = 0.07
SMOOTH_WALL_ITERATIONS = 12  # fixed-point iterations of the smooth-wall log law


def rough_wall_shear_velocity(U1: np.ndarray, y1: float, roughness: float, kappa: float) -> np.ndarray:
    """Signed shear velocity u* = kappa U_1 / ln(30 y_1/k_s) of the rough-wall function [m/s].

    Parameters
    ----------
    U1 : numpy.ndarray
        Velocity at the first cell centre [m/s].
    y1 : float
        Height of the first cell centre above the bed level [m], > k_s/30.
    roughness : float
        Equivalent roughness k_s [m].
    kappa : float
        Von Karman constant.
    """
    return kappa * U1 / np.log(30.0 * y1 / roughness)


def smooth_wall_shear_velocity(U1: np.ndarray, y1: float, viscosity: float, kappa: float,
                               iterations: int = SMOOTH_WALL_ITERATIONS) -> np.ndarray:
    """Signed shear velocity of the smooth-wall function (sublayer or log law) [m/s].

    Solves U_1 = (u*/kappa) ln(E u* y_1/nu) by fixed-point iteration, starting
    from and falling back to the viscous sublayer u*^2 = nu |U_1|/y_1.
    """
    speed = np.abs(U1)
    u_lam = np.sqrt(viscosity * speed / y1)
    u_star = np.maximum(u_lam, 1e-12)
    for _ in range(iterations):
        y_plus = np.maximum(u_star * y1 / viscosity, SUBLAYER_Y_PLUS)
        u_star = kappa * speed / np.log(SMOOTH_WALL_E * y_plus)
    in_sublayer = u_lam * y1 / viscosity < SUBLAYER_Y_PLUS
    return np.sign(U1) * np.where(in_sublayer, u_lam, u_star)


def wall_drag_coefficient(U1: np.ndarray, u_star: np.ndarray) -> np.ndarray:
    """c >= 0 with tau_w/rho = u*|u*| = c U_1, for an implicit wall stress [m/s]."""
    speed = np.abs(U1)
    return np.where(speed > 0.0, u_star * u_star / np.maximum(speed, 1e-300), 0.0)


def wall_turbulence(u_star: np.ndarray, y1: float, constants: KEpsilonConstants
                    ) -> tuple[np.ndarray, np.ndarray]:
    """k_1 = u*^2/sqrt(C_mu) and eps_1 = |u*|^3/(kappa y_1) at the first cell centre."""
    u2 = u_star * u_star
    return u2 / np.sqrt(constants.C_mu), np.abs(u_star) * u2 / (constants.kappa * y1)


def wall_velocity_gradient(u_star: np.ndarray, y1: float, kappa: float) -> np.ndarray:
    """Log-law gradient dU/dy = u*/(kappa y_1) next to the wall [1/s]."""
    return u_star / (kappa * y1)


def surface_dissipation(k_surf: np.ndarray, depth: float, constants: KEpsilonConstants) -> np.ndarray:
    """Free-surface value eps_surf = C_mu^(3/4) k_surf^(3/2)/(kappa 0.07 h) [m2/s3] (Celik & Rodi 1984)."""
    return (constants.C_mu**0.75 * k_surf**1.5
            / (constants.kappa * SURFACE_LENGTH_FRACTION * depth))
