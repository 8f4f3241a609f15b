"""Turbulent velocity fluctuations seen by the grains, and the particle source of k.

Fluctuations (DESIGN §4.2). Each grain carries two standard Gaussian draws
(r_u, r_2); the fluctuation is rebuilt every call from the *current* local
turbulence::

    u' = sigma_u r_u,        v' = sigma_v r_v,
    r_v = -gamma r_u + sqrt(1 - gamma^2) r_2,
    sigma_u = c_u sqrt(k),   sigma_v = c_v sqrt(k),
    gamma = nu_t (dU/dy) / (sigma_u sigma_v), clipped to [0, 0.99],

so that <u'v'> = -gamma sigma_u sigma_v = -nu_t dU/dy, the Reynolds stress of
the RANS model (where gamma is not clipped). The intensities follow Nezu's
open-channel laws, u'/u* = 2.30 e^(-y/h), v'/u* = 1.27 e^(-y/h),
k/u*^2 = 4.78 e^(-2y/h), hence c_u = 2.30/sqrt(4.78) = 1.052 and
c_v = 1.27/sqrt(4.78) = 0.581 (Nezu & Nakagawa 1993). The reference paper
(Yeganeh-Bakhtiary et al. 2000) prints 1.108 and 0.036: 1.108 is the
variance ratio u'^2/k = 1.052^2, and 0.036 is a misprint. Both coefficients
are configurable.

Discrete random walk: a draw is held for an eddy lifetime
T_e = f 0.15 k/eps (f = 2 by default) set from the local k, eps when it is
drawn, and then redrawn; optionally it is redrawn at every call. With a time
step dt the draw is used in ceil(T_e/dt) consecutive calls.

Particle turbulence source (DESIGN §3). The fluctuating part of the drag on
grain i and the rate of work of the fluid's share of it::

    f'_i = F_D(U + u' - u_p) - F_D(U - u_p),
    s_i  = -(u'_i f'_x,i + v'_i f'_y,i)     [W],

the fluid receiving -f'_i. Projected to the cells and divided by
rho (1 - C) V_cell it gives S_k. Because F_D(u_r) = g(|u_r|) u_r with
g(|u_r|)|u_r| increasing, F_D is a monotone map and s_i <= 0 for every grain:
inertial grains drain turbulent energy.

``EddyDispersion.sample`` rebuilds the fluctuations with a compiled loop of the same
operations when it is built (``coupling.kernels.native``; the draws stay numpy's).

References
----------
Nezu, I. & Nakagawa, H. (1993). Turbulence in Open-Channel Flows. IAHR
Monograph, Balkema.

Yeganeh-Bakhtiary, A., Gotoh, H. & Sakai, T. (2000). Applicability of
Euler-Lagrange coupling multiphase-flow model to bed-load transport under high
bottom shear. J. Hydraulic Research 38(5), 389-398.
"""

from __future__ import annotations


import numpy as np

from coupling.config.settings import DispersionConfig
from coupling.kernels import native
from coupling.kernels.drag import DragLaw, drag_force

#: Fraction of k/eps giving the Lagrangian integral time scale of the eddies.
EDDY_TIME_COEFFICIENT = 0.15


def fluctuation_intensities(k, c_u: float = DispersionConfig.c_u, c_v: float = DispersionConfig.c_v):
    """Standard deviations sigma_u = c_u sqrt(k), sigma_v = c_v sqrt(k) [m/s].

    Parameters
    ----------
    k : ndarray
        Turbulent kinetic energy [m^2/s^2], >= 0.
    c_u, c_v : float
        Intensity coefficients [-].

    Returns
    -------
    tuple of ndarray
        (sigma_u, sigma_v), same shape as k.
    """
    root_k = np.sqrt(np.maximum(k, 0.0))
    return c_u * root_k, c_v * root_k


def correlation_coefficient(nu_t, dUdy, sigma_u, sigma_v, max_correlation: float = DispersionConfig.max_correlation):
    """gamma = nu_t dU/dy / (sigma_u sigma_v), clipped to [0, max_correlation].

    Where sigma_u sigma_v = 0 (no turbulence) gamma is 0.

    Parameters
    ----------
    nu_t : ndarray
        Eddy viscosity [m^2/s].
    dUdy : ndarray
        Mean shear dU/dy [1/s].
    sigma_u, sigma_v : ndarray
        Intensities [m/s].
    max_correlation : float
        Upper clip [-].

    Returns
    -------
    ndarray
        gamma [-].
    """
    product = sigma_u * sigma_v
    stress = np.asarray(nu_t * dUdy, dtype=float)
    gamma = np.divide(stress, product, out=np.zeros(np.broadcast(stress, product).shape),
                      where=product > 0.0)
    return gamma.clip(0.0, max_correlation, out=gamma)


def correlated_fluctuations(r_u, r_2, k, nu_t, dUdy, c_u: float = DispersionConfig.c_u, c_v: float = DispersionConfig.c_v,
                            max_correlation: float = DispersionConfig.max_correlation):
    """Velocity fluctuations from standard Gaussian draws and the local turbulence.

    Parameters
    ----------
    r_u, r_2 : ndarray, shape (n,)
        Independent standard Gaussian numbers.
    k, nu_t, dUdy : ndarray, shape (n,)
        k [m^2/s^2], nu_t [m^2/s] and dU/dy [1/s] at the grains.
    c_u, c_v : float
        Intensity coefficients [-].
    max_correlation : float
        Upper clip of gamma [-].

    Returns
    -------
    tuple of ndarray, shape (n,)
        (u', v') [m/s], new arrays.
    """
    sigma_u, sigma_v = fluctuation_intensities(k, c_u, c_v)
    gamma = correlation_coefficient(nu_t, dUdy, sigma_u, sigma_v, max_correlation)
    r_v = np.sqrt(1.0 - gamma * gamma) * r_2 - gamma * r_u
    return sigma_u * r_u, sigma_v * r_v


def eddy_lifetime(k, eps, lifetime_factor: float = DispersionConfig.lifetime_factor):
    """Eddy lifetime T_e = f 0.15 k/eps [s]; 0 where eps <= 0 (redraw at once).

    Parameters
    ----------
    k, eps : ndarray
        k [m^2/s^2] and eps [m^2/s^3] at the grains.
    lifetime_factor : float
        f [-].

    Returns
    -------
    ndarray
        T_e [s].
    """
    k = np.asarray(k, dtype=float)
    eps = np.asarray(eps, dtype=float)
    scale = lifetime_factor * EDDY_TIME_COEFFICIENT
    return np.divide(scale * k, eps, out=np.zeros(np.broadcast(k, eps).shape), where=eps > 0.0)


def particle_turbulence_source(u_rel_mean, u_fluct, diameter, density, viscosity,
                               law: DragLaw | str = "reference", voidage=None) -> np.ndarray:
    """Rate of work of the fluctuating drag on the fluid, per grain.

    Parameters
    ----------
    u_rel_mean : ndarray, shape (n, 2)
        Mean relative velocity U - u_p [m/s].
    u_fluct : ndarray, shape (n, 2)
        Fluctuation seen by each grain (u', v') [m/s].
    diameter : float or ndarray, shape (n,)
        Grain diameter [m].
    density : float
        Fluid density rho [kg/m^3].
    viscosity : float
        Kinematic viscosity nu [m^2/s].
    law : DragLaw or str
        Drag law (as in `coupling.kernels.drag.drag_force`).
    voidage : float or ndarray, optional
        1 - C at the grains, for ``"di_felice"``.

    Returns
    -------
    ndarray, shape (n,)
        s_i = -(u'_i f'_x,i + v'_i f'_y,i) [W], <= 0. Project to the cells and
        divide by rho (1 - C) V_cell to get S_k [m^2/s^3].
    """
    u_rel_mean = np.asarray(u_rel_mean, dtype=float)
    u_fluct = np.asarray(u_fluct, dtype=float)
    if u_fluct.shape != u_rel_mean.shape:
        raise ValueError(f"u_fluct {u_fluct.shape} and u_rel_mean {u_rel_mean.shape} must have the same shape")
    f_total = drag_force(u_rel_mean + u_fluct, diameter, density, viscosity, law, voidage)
    f_mean = drag_force(u_rel_mean, diameter, density, viscosity, law, voidage)
    f_fluct = f_total - f_mean
    return -(u_fluct[:, 0] * f_fluct[:, 0] + u_fluct[:, 1] * f_fluct[:, 1])


_NO_DRAWS = np.zeros((2, 0))


class EddyDispersion:
    """Per-grain state of the discrete random walk of the fluctuations seen by grains.

    The state is kept per LIGGGHTS atom id (positive integers, any order, gaps
    allowed), in arrays indexed by id that grow with the largest id seen, so
    that LIGGGHTS' reordering of its arrays between intervals does not matter.
    Expired draws are made in increasing id order, so the result does not
    depend on the order of the ids in a call either.

    Parameters
    ----------
    seed : int or numpy.random.SeedSequence
        Seed of the private `numpy.random.Generator` (PCG64).
    parameters : DispersionConfig
        Model settings.
    """

    def __init__(self, seed, parameters: DispersionConfig = DispersionConfig()) -> None:
        if not isinstance(parameters, DispersionConfig):
            raise TypeError(f"parameters must be a DispersionConfig, got {type(parameters).__name__}")
        if isinstance(seed, np.random.Generator):
            raise TypeError("pass an int or a SeedSequence as seed; the generator is private state")
        self.parameters = parameters
        self._rng = np.random.Generator(np.random.PCG64(seed))
        self._r_u = np.zeros(0)
        self._r_2 = np.zeros(0)
        self._remaining = np.zeros(0)  # remaining eddy lifetime [s]; <= 0: redraw at next call
        self._seen = np.zeros(0, dtype=bool)

    def _grow(self, max_id: int) -> None:
        size = self._r_u.size
        if max_id < size:
            return
        new_size = max(max_id + 1, 2 * size, 64)
        pad = new_size - size
        self._r_u = np.concatenate([self._r_u, np.zeros(pad)])
        self._r_2 = np.concatenate([self._r_2, np.zeros(pad)])
        self._remaining = np.concatenate([self._remaining, np.zeros(pad)])
        self._seen = np.concatenate([self._seen, np.zeros(pad, dtype=bool)])

    def sample(self, ids, k, eps, nu_t, dUdy, dt: float):
        """Fluctuations seen by the grains over the next interval of length dt.

        Draws new Gaussian numbers for grains seen for the first time and for
        those whose eddy lifetime has run out (for all with
        ``redraw_every_step``), then rescales the stored draws with the local
        turbulence and counts the lifetimes down by dt.

        Parameters
        ----------
        ids : ndarray of int, shape (n,)
            Atom ids, positive and unique.
        k, eps, nu_t, dUdy : ndarray, shape (n,)
            k [m^2/s^2], eps [m^2/s^3], nu_t [m^2/s], dU/dy [1/s] at the grains.
        dt : float
            Coupling interval [s], > 0.

        Returns
        -------
        tuple of ndarray, shape (n,)
            (u', v') [m/s], new arrays.
        """
        if not dt > 0.0:
            raise ValueError(f"dt = {dt!r} is not allowed: must be > 0 s")
        ids = np.asarray(ids)
        if ids.ndim != 1 or ids.dtype.kind not in "iu":  # integers
            raise ValueError("ids must be a 1-D array of integers")
        if ids.size == 0:
            return np.zeros(0), np.zeros(0)
        if native.enabled:  # the same loops compiled (`coupling.kernels.native`)
            return self._sample_compiled(ids, k, eps, nu_t, dUdy, dt)
        if ids.min() < 1:
            raise ValueError("atom ids must be positive")
        self._grow(int(ids.max()))
        p = self.parameters

        if p.redraw_every_step:
            position = np.arange(ids.size)
        else:
            position = np.flatnonzero(self._remaining[ids] <= 0.0)
        if position.size:
            expired = ids[position]
            if (expired[1:] < expired[:-1]).any():
                order = np.argsort(expired, kind="stable")
                expired, position = expired[order], position[order]
            if (expired[1:] == expired[:-1]).any():
                raise ValueError("ids must be unique")
            draws = self._rng.standard_normal((2, expired.size))
            self._r_u[expired] = draws[0]
            self._r_2[expired] = draws[1]
            self._seen[expired] = True
            # Lifetimes start from the local k/eps at the grains that redraw.
            self._remaining[expired] = eddy_lifetime(np.asarray(k)[position], np.asarray(eps)[position],
                                                     p.lifetime_factor)

        u_fluct, v_fluct = correlated_fluctuations(self._r_u[ids], self._r_2[ids], k, nu_t, dUdy,
                                                   p.c_u, p.c_v, p.max_correlation)
        self._remaining[ids] -= dt
        return u_fluct, v_fluct

    def _sample_compiled(self, ids: np.ndarray, k, eps, nu_t, dUdy, dt: float):
        """``sample``'s loops compiled (``native.expired_eddies`` and ``native.fluctuations``),
        with the same draws from the same stream: the numbers of the numpy code to the bit."""
        p = self.parameters
        ids = np.ascontiguousarray(ids, dtype=np.intp)
        expired, position, top = native.expired_eddies(ids, self._remaining, p.redraw_every_step)
        if expired is None:  # an id beyond the per-id arrays: grow them and look again
            self._grow(top)
            expired, position, _ = native.expired_eddies(ids, self._remaining, p.redraw_every_step)
        draws = self._rng.standard_normal((2, expired.size)) if expired.size else _NO_DRAWS
        return native.fluctuations(ids, expired, position, draws, k, eps, p.lifetime_factor * EDDY_TIME_COEFFICIENT,
                                   self._r_u, self._r_2, self._seen, self._remaining, nu_t, dUdy,
                                   p.c_u, p.c_v, p.max_correlation, dt)

    def per_id_state(self, max_id: int) -> list[np.ndarray]:
        """The per-id state arrays, grown to hold ``max_id`` (views: for the MPI hand-over
        of grains that change rank, ``coupling.kernels.handover``; stale after the next ``sample``)."""
        self._grow(int(max_id))
        return [self._r_u, self._r_2, self._remaining, self._seen]

    def forget(self, ids) -> None:
        """Mark grains (e.g. deleted ones whose id may be reused) for a fresh draw."""
        ids = np.asarray(ids, dtype=np.intp)
        ids = ids[ids < self._r_u.size]
        self._remaining[ids] = 0.0
        self._seen[ids] = False

    def state_dict(self) -> dict:
        """Checkpointable state: plain numpy arrays and the generator state.

        Returns
        -------
        dict
            ``ids`` (int64, ids with a draw), ``r_u``, ``r_2``,
            ``remaining_lifetime`` (float64, copies) and ``bit_generator``
            (the dict of ``Generator.bit_generator.state``: numpy's PCG64 state,
            str and int only, so a checkpoint stores it as plain data).
        """
        ids = np.flatnonzero(self._seen).astype(np.int64)
        return {
            "ids": ids,
            "r_u": self._r_u[ids].copy(),
            "r_2": self._r_2[ids].copy(),
            "remaining_lifetime": self._remaining[ids].copy(),
            "bit_generator": self._rng.bit_generator.state,
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore a state produced by `state_dict` (replaces the current one)."""
        required = ("ids", "r_u", "r_2", "remaining_lifetime", "bit_generator")
        missing = [key for key in required if key not in state]
        if missing:
            raise ValueError(f"dispersion state lacks {missing}")
        ids = np.asarray(state["ids"], dtype=np.intp)
        arrays = [np.asarray(state[key], dtype=float) for key in ("r_u", "r_2", "remaining_lifetime")]
        if ids.ndim != 1 or any(a.shape != ids.shape for a in arrays):
            raise ValueError("dispersion state arrays must be 1-D and of the same length as ids")
        if ids.size and ids.min() < 1:
            raise ValueError("dispersion state ids must be positive")
        rng = np.random.Generator(np.random.PCG64())
        rng.bit_generator.state = state["bit_generator"]
        self._rng = rng
        self._r_u = np.zeros(0)
        self._r_2 = np.zeros(0)
        self._remaining = np.zeros(0)
        self._seen = np.zeros(0, dtype=bool)
        if ids.size:
            self._grow(int(ids.max()))
            self._r_u[ids], self._r_2[ids], self._remaining[ids] = arrays
            self._seen[ids] = True
