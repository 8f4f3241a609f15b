"""The reference laws drawn in the report (DESIGN 7), on top of the fluid's own diagnostics.

The log law U = (u*/kappa) ln(30 y/k_s), its depth mean and the kappa diagnostic
D = (kappa d/u*)(-<uv>/nu_t)(y/d) are those of :mod:`cfd.diagnostics`; the Shields number
and Phi those of :mod:`coupling.config.sediment`. Defined here, because only the report
draws them:

- Reynolds stress of uniform clear-water flow, -<uv>/u*^2 = 1 - y/h;
- parabolic eddy viscosity nu_t/(u* h) = kappa (y/h)(1 - y/h);
- Nezu's turbulent kinetic energy, k/u*^2 = 4.78 exp(-2 y/h) (Nezu & Nakagawa 1993);
- bed-load laws Phi(tau*): Meyer-Peter & Mueller 8 (tau* - 0.047)^1.5, Wong & Parker
  3.97 (tau* - 0.0495)^1.5, Fernandez Luque & van Beek 5.7 (tau* - 0.045)^1.5, Nielsen
  12 tau*^0.5 (tau* - 0.05), Wilson (sheet flow) 12 tau*^1.5; each is 0 below its
  critical Shields number;
- the steady clear-water k-epsilon solution of a run's flow condition
  (:func:`clear_water_profile`).
"""

from __future__ import annotations

import logging

import numpy as np

from cfd.config import KEpsilonConstants

logger = logging.getLogger(__name__)

KAPPA = KEpsilonConstants().kappa
KAPPA_LOW = 0.3  # the reduced kappa reported over saltating grains (DESIGN 1)
NEZU_K = 4.78


def clear_water_reynolds_stress(eta):
    """-<uv>/u*^2 = 1 - y/h of uniform clear-water flow at relative heights ``eta`` = y/h."""
    return 1.0 - np.asarray(eta, dtype=float)


def parabolic_eddy_viscosity(eta, kappa: float = KAPPA):
    """nu_t/(u* h) = kappa (y/h)(1 - y/h) at relative heights ``eta`` = y/h."""
    eta = np.asarray(eta, dtype=float)
    return kappa * eta * (1.0 - eta)


def nezu_tke(eta):
    """k/u*^2 = 4.78 exp(-2 y/h) (Nezu & Nakagawa 1993) at relative heights ``eta`` = y/h."""
    return NEZU_K * np.exp(-2.0 * np.asarray(eta, dtype=float))


def _excess(tau, critical: float, power: float = 1.5):
    return np.maximum(np.asarray(tau, dtype=float) - critical, 0.0) ** power


def meyer_peter_mueller(tau):
    """Phi = 8 (tau* - 0.047)^1.5 (Meyer-Peter & Mueller 1948)."""
    return 8.0 * _excess(tau, 0.047)


def wong_parker(tau):
    """Phi = 3.97 (tau* - 0.0495)^1.5 (Wong & Parker 2006)."""
    return 3.97 * _excess(tau, 0.0495)


def fernandez_luque_van_beek(tau):
    """Phi = 5.7 (tau* - 0.045)^1.5 (Fernandez Luque & van Beek 1976)."""
    return 5.7 * _excess(tau, 0.045)


def nielsen(tau):
    """Phi = 12 tau*^0.5 (tau* - 0.05) (Nielsen 1992)."""
    tau = np.asarray(tau, dtype=float)
    return 12.0 * np.sqrt(tau) * _excess(tau, 0.05, power=1.0)


def wilson(tau):
    """Phi = 12 tau*^1.5 (Wilson 1987, sheet flow)."""
    return 12.0 * np.asarray(tau, dtype=float) ** 1.5


BEDLOAD_LAWS = {
    "Meyer-Peter & Müller": meyer_peter_mueller,
    "Wong & Parker": wong_parker,
    "Fernandez Luque & van Beek": fernandez_luque_van_beek,
    "Nielsen": nielsen,
    "Wilson": wilson,
}

_CLEAR_WATER: dict = {}


def clear_water_profile(run) -> dict | None:
    """The steady clear-water k-epsilon solution of a run's flow condition (same grid), or None.

    ``run`` is a :class:`coupling.tools.report.loading.RunResult`. The solution is the
    reference against which the particles' effect is read: the k-epsilon model has a wake
    of its own, so the kappa diagnostic departs from 1 in the outer flow even without grains.
    None for an erodible bed (no clear-water counterpart).
    """
    case = run.config
    if run.bed != "fixed":
        return None
    key = (case.flow.slope, case.flow.depth, case.roughness, case.grid.ny, case.grid.stretching, case.flow.surface)
    if key not in _CLEAR_WATER:
        try:
            from cfd.clearwater import clearwater_json

            _CLEAR_WATER[key] = clearwater_json(slope=key[0], depth=key[1], ks=key[2], nx=1, ny=key[3],
                                                stretching=key[4], surface=key[5])["profile"]
        except Exception as exc:  # a report must not fail for want of its reference line
            logger.warning("no clear-water reference for %s: %s", run.label, exc)
            _CLEAR_WATER[key] = None
    profile = _CLEAR_WATER[key]
    return None if profile is None else {k: np.asarray(v, dtype=float) for k, v in profile.items()}
