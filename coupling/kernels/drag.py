"""Fluid drag on single grains and the still-water terminal velocity.

Drag force on a sphere of diameter d in a fluid of density rho and kinematic
viscosity nu (DESIGN §4.1, Yeganeh-Bakhtiary, Gotoh & Sakai 2000)::

    F_D = 1/2 rho C_D A_2 d^2 |u_r| u_r,    A_2 = pi/4,
    C_D = C_Dinf + 24 / Re_p,               C_Dinf = 0.4,   Re_p = |u_r| d / nu,

with u_r = U + u' - u_p the velocity of the fluid relative to the grain.
Substituting C_D gives the form used here, which has no division by Re_p::

    F_D = (pi/8) rho d^2 (C_Dinf |u_r| + 24 nu / d) u_r
        = (pi/8) rho C_Dinf d^2 |u_r| u_r + 3 pi rho nu d u_r,

so the force is finite at u_r = 0 and tends to the Stokes drag 3 pi mu d u_r
(mu = rho nu) as Re_p -> 0. (The appendix of the reference paper squares the
relative velocity once too often in its force equations; the form above is the
dimensionally correct one, DESIGN §3.)

Voidage correction for dense layers, Di Felice (1994) in its usual superficial form
(as in CFDEMcoupling; DESIGN §4.1)::

    F_D = 1/2 rho C_D(Re_s) A_2 d^2 |u_r| u_r alpha^(2 - chi),
    Re_s = alpha |u_r| d / nu,
    C_D(Re_s) = (0.63 + 4.8 Re_s^(-1/2))^2                (Dallavalle),
    chi = 3.7 - 0.65 exp(-(1.5 - log10 Re_s)^2 / 2),

with alpha = 1 - C the fluid fraction at the grain and u_r the interstitial relative
velocity (the fluid velocity of the RANS model). The Dallavalle coefficient is the one
Di Felice's voidage function was fitted with; with C = 0 the law is the single-particle
Dallavalle drag, not the reference law above. Written without a division by Re_s::

    F_D = (pi/8) rho nu d alpha^(1 - chi) (0.3969 Re_s + 6.048 Re_s^(1/2) + 23.04) u_r,

finite at u_r = 0 (chi -> 3.7 as Re_s -> 0). The older interstitial form
F_ref(u_r) alpha^(-chi) was 3-11 times too stiff in a packed bed and is not used.

The standard drag curve of a single sphere (law ``"standard"``), the recommended
correlations of Clift, Grace & Weber (1978, Table 5.2), piecewise in w = log10 Re_p::

    Re_p < 0.01            C_D = 3/16 + 24/Re_p
    0.01 <= Re_p < 20      C_D = (24/Re_p) (1 + 0.1315 Re_p^(0.82 - 0.05 w))
    20 <= Re_p < 260       C_D = (24/Re_p) (1 + 0.1935 Re_p^0.6305)
    260 <= Re_p < 1500     log10 C_D = 1.6435 - 1.1242 w + 0.1558 w^2
    1500 <= Re_p < 1.2e4   log10 C_D = -2.4571 + 2.5558 w - 0.9295 w^2 + 0.1049 w^3
    1.2e4 <= Re_p < 4.4e4  log10 C_D = -1.9181 + 0.6370 w - 0.0636 w^2
    4.4e4 <= Re_p          log10 C_D = -4.3390 + 1.5809 w - 0.1546 w^2

(the last range is the subcritical one, to Re_p = 3.38e5; the drag crisis beyond is not
modelled: a 5 mm grain in water would need |u_r| = 68 m/s to reach it). The pieces join
to within 1 % at the range limits. It follows the standard drag curve to Re_p ~ 10^5,
where the reference law C_D = 0.4 + 24/Re_p is 19-44 % low at Re_p = 50-500. The force is
written with C_D Re_p, which tends to 24 as Re_p -> 0 (no division by Re_p):
F_D = (pi/8) rho nu d (C_D Re_p) u_r.

The coefficients of one grain diameter are computed by a compiled loop of the same
operations when it is built (``coupling.kernels.native``; the C library's log10, pow and exp
may differ from numpy's in the last bits).

References
----------
Clift, R., Grace, J. R. & Weber, M. E. (1978). Bubbles, Drops, and Particles.
Academic Press, New York, Table 5.2, p. 112.

Di Felice, R. (1994). The voidage function for fluid-particle interaction
systems. Int. J. Multiphase Flow 20(1), 153-159.

Yeganeh-Bakhtiary, A., Gotoh, H. & Sakai, T. (2000). Applicability of
Euler-Lagrange coupling multiphase-flow model to bed-load transport under high
bottom shear. J. Hydraulic Research 38(5), 389-398.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.optimize import brentq

from coupling.config.settings import A_2, A_3, DRAG_LAWS
from coupling.kernels import native

@dataclass(frozen=True)
class DragLaw:
    """Choice of drag law.

    Parameters
    ----------
    name : str
        ``"reference"``: C_D = C_Dinf + 24/Re_p on an isolated grain.
        ``"di_felice"``: the superficial Di Felice (1994) law with the
        Dallavalle coefficient (module docstring); needs the voidage at each grain.
        ``"standard"``: the standard drag curve of a single sphere, Clift, Grace &
        Weber (1978) Table 5.2 (module docstring), valid to Re_p ~ 10^5.
    c_d_infinity : float
        Drag coefficient at high Reynolds number C_Dinf [-] of the reference law,
        default 0.4 (the other laws do not use it).
    """

    name: str = "reference"
    c_d_infinity: float = 0.4

    def __post_init__(self) -> None:
        if self.name not in DRAG_LAWS:
            raise ValueError(
                f"drag law name = {self.name!r} is not allowed: must be one of {DRAG_LAWS}"
            )
        if not (np.isfinite(self.c_d_infinity) and self.c_d_infinity >= 0.0):
            raise ValueError(
                f"drag law c_d_infinity = {self.c_d_infinity!r} is not allowed: must be >= 0"
            )

    @classmethod
    def coerce(cls, law: "DragLaw | str") -> "DragLaw":
        """Return ``law`` as a `DragLaw` (a name gives the default coefficients)."""
        if isinstance(law, DragLaw):
            return law
        if isinstance(law, str):
            return _named_drag_law(law)
        raise TypeError(f"drag law must be a DragLaw or one of {DRAG_LAWS}, got {law!r}")


@lru_cache(maxsize=None)
def _named_drag_law(name: str) -> DragLaw:
    """The `DragLaw` of a name with its default coefficients (cached: the coupler names its
    law every interval, and the law is immutable)."""
    return DragLaw(name=name)


def reference_drag_coefficient(re_p, c_d_infinity: float = 0.4):
    """Drag coefficient of the reference model C_D = C_Dinf + 24/Re_p.

    Parameters
    ----------
    re_p : float or ndarray
        Particle Reynolds number |u_r| d / nu [-], >= 0.
    c_d_infinity : float
        High-Reynolds-number limit C_Dinf [-].

    Returns
    -------
    float or ndarray
        C_D [-]; ``inf`` where Re_p = 0 (no warning). The force itself is
        finite there: `drag_force` never forms C_D, it uses C_D Re_p, which
        tends to 24.
    """
    re_p = np.asarray(re_p, dtype=float)
    with np.errstate(divide="ignore"):
        c_d = c_d_infinity + 24.0 / re_p
    return c_d[()] if c_d.ndim == 0 else c_d


def di_felice_exponent(re_p):
    """Exponent chi = 3.7 - 0.65 exp(-(1.5 - log10 Re_p)^2 / 2) of Di Felice (1994).

    Parameters
    ----------
    re_p : float or ndarray
        Particle Reynolds number [-], >= 0.

    Returns
    -------
    float or ndarray
        chi [-], between 3.05 and 3.7; 3.7 at Re_p = 0.
    """
    re_p = np.asarray(re_p, dtype=float)
    with np.errstate(divide="ignore"):
        log_re = np.log10(re_p)
    chi = 3.7 - 0.65 * np.exp(-0.5 * (1.5 - log_re) ** 2)
    return chi[()] if chi.ndim == 0 else chi


#: Clift, Grace & Weber (1978) Table 5.2 above Re_p = 260: (lower limit of Re_p, polynomial
#: coefficients of log10 C_D in w = log10 Re_p, lowest power first)
_CGW_LOG_RANGES = (
    (260.0, (1.6435, -1.1242, 0.1558)),
    (1500.0, (-2.4571, 2.5558, -0.9295, 0.1049)),
    (1.2e4, (-1.9181, 0.6370, -0.0636)),
    (4.4e4, (-4.3390, 1.5809, -0.1546)),
)

#: Upper limits of Re_p of the ranges of the standard curve, lowest first: below 0.01, the two
#: power laws (to 20 and to 260), the ranges of _CGW_LOG_RANGES (to 4.4e4 and to inf)
_RANGE_UPPER = np.array([0.01, 20.0, 260.0] + [lower for lower, _ in _CGW_LOG_RANGES[1:]] + [np.inf])


def standard_drag_times_reynolds(re_p):
    """C_D Re_p of the standard drag curve, Clift, Grace & Weber (1978) Table 5.2.

    Parameters
    ----------
    re_p : float or ndarray
        Particle Reynolds number |u_r| d / nu [-], >= 0.

    Returns
    -------
    float or ndarray
        C_D Re_p [-]; 24 at Re_p = 0 (Stokes). C_D is this divided by Re_p.
    """
    re_p = np.asarray(re_p, dtype=float)
    out = 24.0 + 0.1875 * re_p  # Re_p < 0.01: C_D = 3/16 + 24/Re_p
    positive = re_p > 0.0
    w = np.log10(np.where(positive, re_p, 1.0))
    # the range of each Re_p: k where _RANGE_UPPER[k - 1] <= Re_p < _RANGE_UPPER[k] (0 below
    # 0.01; inf and NaN in none: they keep ``out``); each range's formula is evaluated only
    # when some Re_p lies in it (else np.where would keep ``out`` as it is)
    band = np.searchsorted(_RANGE_UPPER, re_p, side="right")
    present = np.bincount(np.ravel(band), minlength=_RANGE_UPPER.size + 1) > 0
    if present[1]:
        out = np.where(band == 1, 24.0 * (1.0 + 0.1315 * re_p ** (0.82 - 0.05 * w)), out)
    if present[2]:
        out = np.where(band == 2, 24.0 * (1.0 + 0.1935 * re_p ** 0.6305), out)
    for k, (_, coefficients) in enumerate(_CGW_LOG_RANGES, start=3):
        if present[k]:
            log_c_d = sum(c * w**power for power, c in enumerate(coefficients))
            out = np.where(band == k, re_p * 10.0**log_c_d, out)
    return out[()] if out.ndim == 0 else out


def standard_drag_coefficient(re_p):
    """C_D of the standard drag curve (`standard_drag_times_reynolds` / Re_p).

    Parameters
    ----------
    re_p : float or ndarray
        Particle Reynolds number [-], > 0 (``inf`` at 0, no warning).

    Returns
    -------
    float or ndarray
        C_D [-].
    """
    re_p = np.asarray(re_p, dtype=float)
    with np.errstate(divide="ignore"):
        c_d = standard_drag_times_reynolds(re_p) / re_p
    return c_d[()] if np.ndim(c_d) == 0 else c_d


def law_scale(law: DragLaw, density: float, viscosity: float) -> float:
    """The constant factor of beta that the compiled loops of ``law`` take (``coupling.kernels.
    native``): pi/8 rho for ``"reference"`` [kg/m3], pi/8 rho nu for the others [kg/(m s)]."""
    return 0.125 * np.pi * density if law.name == "reference" else 0.125 * np.pi * density * viscosity


def drag_coefficient(u_rel, diameter, density, viscosity, law: DragLaw | str = "reference", voidage=None):
    """Drag coefficient of each grain beta_i = |F_D,i| / |u_r,i| >= 0 [kg/s], F_D = beta u_r.

    Parameters are those of `drag_force`. Finite where u_r = 0 (the Stokes limit).

    Returns
    -------
    ndarray, shape (n,)
        beta [kg/s] (a new array).
    """
    law = DragLaw.coerce(law)
    u_rel = np.asarray(u_rel, dtype=float)
    if u_rel.ndim != 2 or u_rel.shape[1] not in (2, 3):
        raise ValueError(f"u_rel must have shape (n, 2) or (n, 3), got {u_rel.shape}")
    d = np.asarray(diameter, dtype=float)
    if law.name == "di_felice" and voidage is None:
        raise ValueError("drag law 'di_felice' needs the voidage (1 - C) at each grain")
    if native.enabled and d.ndim == 0 and law.name in native.LAW_CODES:  # the same loop compiled (`native`)
        scale = law_scale(law, density, viscosity)
        alpha = None if voidage is None or law.name != "di_felice" else np.broadcast_to(
            np.asarray(voidage, dtype=float), u_rel.shape[:1])
        return native.drag_coefficient(u_rel, law.name, scale, float(d), law.c_d_infinity, viscosity, alpha)
    speed = np.sqrt(np.einsum("ij,ij->i", u_rel, u_rel))
    if law.name == "reference":
        # (pi/8) rho d^2 (C_Dinf |u_r| + 24 nu/d): equal to 1/2 rho C_D A_2 d^2 |u_r|, finite at u_r = 0.
        coefficient = (0.125 * np.pi * density) * d * (law.c_d_infinity * d * speed + 24.0 * viscosity)
    elif law.name == "standard":
        # 1/2 rho C_D A_2 d^2 |u_r| = (pi/8) rho nu d (C_D Re_p), finite at u_r = 0
        coefficient = (0.125 * np.pi * density * viscosity) * d * standard_drag_times_reynolds(speed * d / viscosity)
    else:
        alpha = np.asarray(voidage, dtype=float)
        if np.any(~(alpha > 0.0)) or np.any(alpha > 1.0):
            raise ValueError("voidage must lie in (0, 1] at every grain")
        re_s = alpha * speed * d / viscosity
        chi = di_felice_exponent(re_s)
        # 1/2 rho C_D(Re_s) A_2 d^2 |u_r| alpha^(2 - chi) with C_D |u_r| = (0.63^2 Re_s + 2 0.63 4.8
        # Re_s^(1/2) + 4.8^2) nu/(alpha d): finite at u_r = 0
        coefficient = ((0.125 * np.pi * density * viscosity) * d * alpha ** (1.0 - chi)
                       * (0.3969 * re_s + 6.048 * np.sqrt(re_s) + 23.04))
    if np.shape(coefficient) == speed.shape:
        return coefficient  # computed from speed: a new array already
    return np.broadcast_to(coefficient, speed.shape).copy()


def drag_force(u_rel, diameter, density, viscosity, law: DragLaw | str = "reference", voidage=None):
    """Drag force on each grain, F_D = beta u_r (`drag_coefficient`).

    Parameters
    ----------
    u_rel : ndarray, shape (n, 2) or (n, 3)
        Velocity of the fluid relative to the grain u_r = U + u' - u_p [m/s]
        (with the spanwise component, when given, in |u_r|).
    diameter : float or ndarray, shape (n,)
        Grain diameter d [m].
    density : float
        Fluid density rho [kg/m^3].
    viscosity : float
        Kinematic viscosity of the fluid nu [m^2/s].
    law : DragLaw or str
        ``"reference"``, ``"di_felice"`` or ``"standard"`` (see the module docstring).
    voidage : float or ndarray, shape (n,), optional
        Fluid volume fraction at the grain eps = 1 - C [-], in (0, 1]. Required
        by ``"di_felice"``, ignored by the others.

    Returns
    -------
    ndarray, shape of u_rel
        Drag force on the grains F_D [N] (a new array). The force on the fluid
        is minus this.
    """
    beta = drag_coefficient(u_rel, diameter, density, viscosity, law, voidage)
    return beta[:, None] * np.asarray(u_rel, dtype=float)


def terminal_velocity(diameter: float, density_ratio: float, density: float, viscosity: float,
                      gravity: float, law: DragLaw | str = "reference", voidage: float = 1.0) -> float:
    """Terminal settling velocity of a single grain in still water.

    Solves the force balance (sigma - rho) A_3 d^3 g = |F_D(w)| for the settling
    speed w with Brent's method (scipy.optimize.brentq).

    Parameters
    ----------
    diameter : float
        Grain diameter d [m].
    density_ratio : float
        sigma / rho [-], > 1.
    density : float
        Fluid density rho [kg/m^3].
    viscosity : float
        Kinematic viscosity nu [m^2/s].
    gravity : float
        Gravitational acceleration g [m/s^2].
    law : DragLaw or str
        Drag law.
    voidage : float
        Fluid volume fraction around the grain, used by ``"di_felice"``; 1 for
        an isolated grain (the default).

    Returns
    -------
    float
        Settling speed w [m/s], > 0.
    """
    checks = [
        ("diameter", diameter, diameter > 0.0, "> 0 m"),
        ("density_ratio", density_ratio, density_ratio > 1.0, "> 1"),
        ("density", density, density > 0.0, "> 0 kg/m^3"),
        ("viscosity", viscosity, viscosity > 0.0, "> 0 m^2/s"),
        ("gravity", gravity, gravity > 0.0, "> 0 m/s^2"),
        ("voidage", voidage, 0.0 < voidage <= 1.0, "in (0, 1]"),
    ]
    for name, value, ok, allowed in checks:
        if not ok:
            raise ValueError(f"terminal_velocity: {name} = {value!r} is not allowed: must be {allowed}")
    law = DragLaw.coerce(law)
    weight = (density_ratio - 1.0) * density * A_3 * diameter**3 * gravity
    voidage_arr = np.array([voidage])

    def imbalance(w: float) -> float:
        force = drag_force(np.array([[0.0, w]]), diameter, density, viscosity, law, voidage_arr)
        return force[0, 1] - weight

    # Each drag term alone bounds w from above; the voidage factor alpha^(1 - chi) >= 1 only
    # adds drag. The Stokes term is 24 nu/d (reference, and the least C_D Re_p of the
    # standard curve) or 23.04 nu/d (Dallavalle).
    stokes_coefficient = 23.04 if law.name == "di_felice" else 24.0
    upper = weight / (0.125 * np.pi * density * viscosity * diameter * stokes_coefficient)
    if law.name != "di_felice" and law.c_d_infinity > 0.0:
        upper = min(upper, np.sqrt(weight / (0.5 * density * law.c_d_infinity * A_2 * diameter**2)))
    return float(brentq(imbalance, 0.0, 1.01 * upper, xtol=1e-14, rtol=1e-13))


def terminal_velocity_scale(diameter: float, density_ratio: float, density: float, viscosity: float,
                            gravity: float, law: DragLaw | str, terminal_velocity: float) -> float:
    """Factor s on the drag of ``law`` that makes a single grain settle in still water at the
    measured ``terminal_velocity`` w_s [m/s] (DESIGN 4.1: irregular natural grains settle
    slower than spheres of the same nominal diameter).

    The force balance of the scaled law at w_s, s |F_D(w_s)| = (sigma - rho) A_3 d^3 g, gives
    s = (sigma - rho) A_3 d^3 g / |F_D(w_s)|, with F_D of an isolated grain (voidage 1). The
    factor multiplies the whole force (and so the drag coefficient beta), at every relative
    velocity and voidage: the shape of the law is kept, its magnitude fitted to the one
    measured number a flume paper gives. s > 1: the grain settles slower than a sphere of its
    nominal diameter (more drag at the same speed).

    Parameters
    ----------
    diameter : float
        Nominal grain diameter d [m].
    density_ratio : float
        sigma / rho [-], > 1.
    density : float
        Fluid density rho [kg/m^3].
    viscosity : float
        Kinematic viscosity nu [m^2/s].
    gravity : float
        g [m/s^2].
    law : DragLaw or str
        Drag law being scaled.
    terminal_velocity : float
        Measured still-water terminal velocity w_s [m/s], > 0.

    Returns
    -------
    float
        s [-], > 0.
    """
    if not terminal_velocity > 0.0:
        raise ValueError(f"terminal_velocity_scale: terminal_velocity = {terminal_velocity!r} is not allowed: "
                         "must be > 0 m/s")
    weight = (density_ratio - 1.0) * density * A_3 * diameter**3 * gravity
    force = drag_force(np.array([[0.0, terminal_velocity]]), diameter, density, viscosity, law, np.array([1.0]))
    return float(weight / force[0, 1])
