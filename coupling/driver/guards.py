"""Run guards checked before a run (DESIGN 4.3; issue "Reliability").

- DEM time step against the Hertz contact time (at least ``MIN_STEPS_PER_CONTACT`` steps
  per contact) and the Rayleigh time (at most ``MAX_RAYLEIGH_FRACTION`` of it);
- coupling interval against the grain response time tau_p (at most a tenth of it);
- fluid CFL number of the explicit streamwise terms (nx > 1).

A violation raises ``ConfigError`` with a suggested value. There is no band of "marginal"
steps per contact that warns: the rebound of a grain from the frozen bed of S1 at 500 MPa
(``scripts/impact_rebound.py --stiffen 10 10 10 --steps 640 192 100``, 100 paired impacts at
(0.8, -0.25) m/s) is the same at 11.6 steps per contact at 10 u* as at 74 (mean v_out^2
+0.02 +- 0.05 %) and at 22.3 (+0.01 +- 0.02 %): the guard's 20 already holds a margin.

Formulas: Hertz contact time t_c = 2.87 (m*^2 / (R* E*^2 v))^(1/5) (Johnson 1985), with
m* = m/2, R* = R/2, E* = E / (2 (1 - nu^2)) for two equal grains and the impact speed v
taken as 10 u*; Rayleigh time T_R = pi R sqrt(rho_p/G) / (0.1631 nu + 0.8766), G = E / (2 (1
+ nu)) (Ning & Thornton); tau_p = w_s (sigma + C_M rho) / ((sigma - rho) g), w_s the terminal
velocity (the case's measured one when given).
"""

from __future__ import annotations

import math

from cfd.config import KEpsilonConstants
from cfd.diagnostics import log_law_velocity

from coupling.config.case import Case
from coupling.config.settings import ConfigError

MIN_STEPS_PER_CONTACT = 20
MAX_RAYLEIGH_FRACTION = 0.3
MAX_INTERVAL_OVER_RESPONSE = 0.1
MAX_CFL = 0.5


def hertz_contact_time(case: Case, impact_speed: float | None = None) -> float:
    p = case.particles
    m = p.inertial_density(case.flow.density) * p.volume
    r = 0.5 * p.diameter
    e_star = p.youngs_modulus / (2.0 * (1.0 - p.poisson_ratio ** 2))
    v = impact_speed or 10.0 * case.shear_velocity
    return 2.87 * ((0.5 * m) ** 2 / (0.5 * r * e_star ** 2 * v)) ** 0.2


def rayleigh_time(case: Case) -> float:
    p = case.particles
    shear_modulus = p.youngs_modulus / (2.0 * (1.0 + p.poisson_ratio))
    rho_p = p.inertial_density(case.flow.density)
    return math.pi * 0.5 * p.diameter * math.sqrt(rho_p / shear_modulus) / (0.1631 * p.poisson_ratio + 0.8766)


def response_time(case: Case) -> float:
    from coupling.kernels.drag import terminal_velocity

    p, f = case.particles, case.flow
    w_s = p.terminal_velocity or terminal_velocity(p.diameter, p.density / f.density, f.density, f.viscosity,
                                                   f.gravity)
    return w_s * p.inertial_density(f.density) / ((p.density - f.density) * f.gravity)


def preflight(case: Case) -> list[str]:
    """Check the guards; raise ``ConfigError`` on a violation, return warnings."""
    warnings = []
    dt = case.dem.timestep
    t_c = hertz_contact_time(case)
    if dt > t_c / MIN_STEPS_PER_CONTACT:
        raise ConfigError(f"dem.timestep = {dt} s resolves a Hertz contact (t_c = {t_c:.3e} s) with only "
                          f"{t_c / dt:.1f} steps; at least {MIN_STEPS_PER_CONTACT} are needed: use "
                          f"dem.timestep <= {t_c / MIN_STEPS_PER_CONTACT:.2e} s or a softer particles.youngs_modulus")
    t_r = rayleigh_time(case)
    if dt > MAX_RAYLEIGH_FRACTION * t_r:
        raise ConfigError(f"dem.timestep = {dt} s exceeds {MAX_RAYLEIGH_FRACTION} of the Rayleigh time "
                          f"{t_r:.3e} s: use dem.timestep <= {MAX_RAYLEIGH_FRACTION * t_r:.2e} s")
    tau = response_time(case)
    interval = case.coupling.interval
    if interval > MAX_INTERVAL_OVER_RESPONSE * tau:
        raise ConfigError(f"coupling.interval = {interval} s is more than {MAX_INTERVAL_OVER_RESPONSE} of the "
                          f"grain response time {tau:.3e} s: use coupling.interval <= "
                          f"{MAX_INTERVAL_OVER_RESPONSE * tau:.2e} s (a whole multiple of dem.timestep)")
    if case.grid.nx > 1:
        u_max = 1.5 * log_law_velocity(case.flow.depth, case.shear_velocity, case.roughness,
                                       KEpsilonConstants().kappa)
        dx = case.domain.length_x / case.grid.nx
        cfl = u_max * interval / dx
        if cfl > MAX_CFL:
            raise ConfigError(f"grid.nx = {case.grid.nx} gives a fluid CFL number {cfl:.2f} > {MAX_CFL} with "
                              f"coupling.interval = {interval} s: use grid.nx <= "
                              f"{int(MAX_CFL * case.domain.length_x / (u_max * interval))} or a shorter interval")
    return warnings


def stiffened(case: Case, factor: float) -> Case:
    """The case with Young's modulus times ``factor`` and a DEM step that keeps the guard.

    The Hertz contact time scales as E^(-2/5) (``hertz_contact_time``), so the DEM step is
    divided by factor^(2/5), rounded down to a whole fraction of the coupling interval:
    dt = interval / ceil(n_DEM factor^(2/5)), n_DEM the steps of an interval of ``case``.
    For factor = 10 the contact time falls by 10^(2/5) = 2.51 and the steps per contact are
    held (DESIGN 4.3: results must be insensitive to the softened modulus).

    Parameters
    ----------
    case : Case
    factor : float
        Multiplier of ``particles.youngs_modulus`` [-], > 0.
    """
    if not factor > 0:
        raise ValueError(f"factor = {factor!r} must be positive")
    steps = math.ceil(case.steps_per_interval * factor ** 0.4 - 1e-9)
    return case.replace(particles={"youngs_modulus": case.particles.youngs_modulus * factor},
                        dem={"timestep": case.coupling.interval / steps})
