"""The grain side of one coupling interval: what the coupler reads of the grains and the drag it gives them.

- ``GrainSample``: the mobile grains of a rank at the start of the last interval.
- ``implicit_drag``: the drag held over an interval, implicit in the grain velocity.
- ``drag_terms``: the drag of each grain in the coupler's form, beta (U - target) plus an
  explicit rest (sheltered grains), with ``implicit_in_grain_velocity``.
- ``interval_impulse``: the impulse the drag gives a grain over an interval of velocity
  Verlet steps.
- ``NonDragForces``: the non-drag force to expect on each grain over the next interval
  (gravity and contacts): the mean over the last one, from its momentum balance, or the
  weight of a grain no contact acts on any more; ``implicit_drag`` needs it.
- ``GrainCount``: the mobile grains expected from one interval to the next, and those lost.

Numpy (``drag_terms`` and ``NonDragForces.estimate`` run the same loops compiled when they are
built, and ``Coupler._write_drag`` its own with ``interval_impulse``'s: ``coupling.kernels.native``);
nothing here calls the engine (``NonDragForces.in_dem`` reads the DEM's gravity from the
configuration).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from cfd.state import MAX_SOLID_FRACTION

from coupling.config.settings import ParticleConfig
from coupling.engine.bed import FluidFacts, gravity_vector
from coupling.kernels import native
from coupling.kernels.drag import DragLaw, drag_coefficient, law_scale
from coupling.kernels.exchange import sheltered_drag, sheltering_factor

log = logging.getLogger(__name__)

#: Relative size of the rest of the engine's force, beyond drag and weight, below which no
#: contact acts on a grain (``NonDragForces.out_of_contact``): summing three forces leaves
#: about 1e-16 of them.
CONTACT_FREE_TOLERANCE = 1e-9


@dataclass
class GrainSample:
    """The mobile grains of this rank at the start of the last interval (copies).

    Positions in fluid coordinates (y above the fluid bed level) [m], velocities [m/s]
    (``fluid_u``, ``fluid_v``: the fluid velocity each grain saw, fluctuation included),
    ``drag`` the drag of the interval [N] (the hook holds it plus the shear lift, when on).
    """

    ids: np.ndarray
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    u: np.ndarray
    v: np.ndarray
    w: np.ndarray
    fluid_u: np.ndarray
    fluid_v: np.ndarray
    drag: np.ndarray


def implicit_drag(explicit: np.ndarray, u_rel: np.ndarray, mass: np.ndarray, other: np.ndarray,
                  interval: float) -> np.ndarray:
    """Drag held over an interval, implicit in the grain velocity.

    With the drag linearised about the current relative velocity, F = (m/tau) u_r, and the
    grain velocity at the end of the interval, u_p + dt (F + G)/m (G: gravity and contacts
    expected over the interval: ``NonDragForces.estimate``), the implicit drag is

        F = (F_exp - (dt/tau) G) / (1 + dt/tau),   dt/tau = dt |F_exp| / (m |u_r|).

    It equals the explicit drag when dt << tau (dilute grains: tau ~ 0.1 s), keeps steady
    states exact (at terminal velocity F_exp = -G gives F = -G), and stays bounded where
    dt/tau is large (the voidage-corrected drag inside a deposit), where an explicit drag
    held for an interval overshoots and blows up. The fluid receives exactly minus it.

    Parameters
    ----------
    explicit : (n, 3) drag at the current relative velocity [N]
    u_rel : (n, 3) relative velocity [m/s]
    mass : (n,) DEM mass of the grains, (sigma + C_M rho) V [kg]
    other : (n, 3) the non-drag force expected on the grains over the interval [N]
    interval : coupling interval [s]

    Returns
    -------
    (n, 3) drag to hold over the interval [N] (a grain at rest relative to the fluid, with
    no drag, keeps F_exp).
    """
    speed = np.sqrt(np.einsum("ij,ij->i", u_rel, u_rel))
    magnitude = np.sqrt(np.einsum("ij,ij->i", explicit, explicit))
    beta = np.divide(magnitude, speed, out=np.zeros_like(speed), where=speed > 0.0)
    implicit_beta, shift = implicit_in_grain_velocity(beta, mass, other, interval)
    # beta'/beta = 1/(1 + dt beta/m); F = (F_exp - (dt beta/m) G)/(1 + dt beta/m)
    factor = np.divide(implicit_beta, beta, out=np.ones_like(beta), where=beta > 0.0)
    return explicit * factor[:, None] - implicit_beta[:, None] * shift


def implicit_in_grain_velocity(beta: np.ndarray, mass: np.ndarray, other: np.ndarray,
                               interval: float) -> tuple[np.ndarray, np.ndarray]:
    """The drag coefficient and the shift of the grain velocity that make a drag
    F = beta u_r, held over an interval, implicit in the grain velocity (``implicit_drag``
    in coefficient form, as the coupler uses it: F = beta' (U + u' - u_p - shift), linear in
    the fluid velocity U).

    beta' = beta / (1 + dt beta/m) and shift = dt G/m, with G the non-drag force expected over
    the interval (``NonDragForces.estimate``).

    Parameters
    ----------
    beta : (n,) drag coefficient |F_D| / |u_r| at the current relative velocity [kg/s]
    mass : (n,) DEM mass of the grains [kg]
    other : (n, 3) non-drag force expected over the interval [N]
    interval : coupling interval [s]
    """
    ratio = interval * beta / mass
    return beta / (1.0 + ratio), other * (interval / mass)[:, None]


def drag_terms(velocity: np.ndarray, u_f: np.ndarray, v_f: np.ndarray, mean_u: np.ndarray, mean_v: np.ndarray,
               concentration: np.ndarray, diameter: float, density: float, viscosity: float, law: DragLaw | str,
               drag_scale: float, sheltering: tuple | None = None, implicit: tuple | None = None) -> tuple:
    """The drag of each grain over an interval in the coupler's form F = beta (U - target) +
    explicit, linear in the mean fluid velocity U (``coupling.coupler.coupler._Drag``).

    A grain sees the fraction s of the mean velocity and of the fluctuation (``sheltering_factor``,
    1 without sheltering); its drag coefficient beta = |F_D| / |u_r| (``drag_coefficient``, times
    ``drag_scale``) is taken at u_r = s U + s u' - u_p, and its drag pulls towards u_p - s u'. With
    ``implicit`` the drag is implicit in the grain velocity (``implicit_in_grain_velocity``), and
    with ``sheltering`` split into beta s (U - target) and an explicit rest (``sheltered_drag``).

    Parameters
    ----------
    velocity : (n, 3) grain velocity u_p [m/s]
    u_f, v_f : (n,) fluctuations (u', v') at the grains [m/s]
    mean_u, mean_v : (n,) mean fluid velocity where the drag samples it [m/s]
    concentration : (n,) C at the grains [-]: the voidage 1 - C, clipped to [1 - MAX_SOLID_FRACTION,
        1], of the law ``"di_felice"`` (unused by the others)
    diameter, density, viscosity, law : of the drag law (``drag_coefficient``; one diameter)
    drag_scale : factor on the drag law (``coupler.drag_scale``)
    sheltering : (y (n,), crest, trough): the grains' heights and the roughness layer of the fixed
        bed [m]; None: no sheltering (s = 1)
    implicit : (mass (n,), other (n, 3), lift (n,), interval): the DEM mass [kg], the non-drag force
        expected over the interval [N] (``NonDragForces.estimate``), to which the shear lift along y
        [N] adds, and the interval [s]; None: the drag explicit in the grain velocity

    Returns
    -------
    (coefficient (n,), target (n, 3), u_mean_rel (n, 3), fluctuation (n, 2), voidage (n,) or None,
    shelter (n,), explicit (n, 3)): the fields of ``_Drag`` of those names (new arrays; voidage None
    unless the law is ``"di_felice"``). The compiled loop (``coupling.kernels.native``) gives the
    same bits.
    """
    law = DragLaw.coerce(law)
    if native.enabled:  # the same arithmetic compiled, in one loop (`coupling.kernels.native`)
        return native.drag_terms(velocity, u_f, v_f, mean_u, mean_v, concentration, law.name,
                                 law_scale(law, density, viscosity), float(diameter), law.c_d_infinity, viscosity,
                                 drag_scale, 1.0 - MAX_SOLID_FRACTION, sheltering, implicit)
    return _drag_terms(velocity, u_f, v_f, mean_u, mean_v, concentration, diameter, density, viscosity, law,
                       drag_scale, sheltering, implicit)


def _drag_terms(velocity, u_f, v_f, mean_u, mean_v, concentration, diameter, density, viscosity, law: DragLaw,
                drag_scale, sheltering, implicit) -> tuple:
    """`drag_terms` in numpy (its definition)."""
    n = len(velocity)
    shelter = None if sheltering is None else sheltering_factor(*sheltering)
    fluctuation = np.empty((n, 2))  # (u', v') in one array: the x and y columns go together below
    if shelter is not None:  # the sheltered grains see the fraction s of the fluid velocity
        np.multiply(u_f, shelter, out=fluctuation[:, 0])
        np.multiply(v_f, shelter, out=fluctuation[:, 1])
        mean_u, mean_v = mean_u * shelter, mean_v * shelter
    else:
        fluctuation[:, 0], fluctuation[:, 1] = u_f, v_f
    u_mean_rel = np.empty((n, 3))
    np.subtract(mean_u, velocity[:, 0], out=u_mean_rel[:, 0])
    np.subtract(mean_v, velocity[:, 1], out=u_mean_rel[:, 1])
    np.negative(velocity[:, 2], out=u_mean_rel[:, 2])
    u_rel = u_mean_rel.copy()
    u_rel[:, :2] += fluctuation
    voidage = (1.0 - concentration).clip(1.0 - MAX_SOLID_FRACTION, 1.0) if law.name == "di_felice" else None
    beta = drag_coefficient(u_rel, diameter, density, viscosity, law, voidage)
    if drag_scale != 1.0:
        beta *= drag_scale
    target = velocity.copy()
    target[:, :2] -= fluctuation
    if implicit is not None:
        mass, other, lift, interval = implicit
        other = other.copy()
        other[:, 1] += lift  # the lift of this interval accelerates the grain too
        beta, shift = implicit_in_grain_velocity(beta, mass, other, interval)
        target += shift
    if shelter is None:
        return beta, target, u_mean_rel, fluctuation, voidage, np.ones(n), np.zeros((n, 3))
    coefficient, explicit = sheltered_drag(beta, target, shelter)
    return coefficient, target, u_mean_rel, fluctuation, voidage, shelter, explicit


def interval_impulse(force: np.ndarray, previous: np.ndarray, steps: int, timestep: float,
                     setup: bool) -> np.ndarray:
    """Impulse the drag hook gives each grain over one interval of ``steps`` DEM steps [N s].

    Velocity Verlet's first half-kick of a run uses the force of the previous step: without
    a setup run, the drag written now (``force``) acts for (steps - 1/2) steps and the
    previous one (``previous``) for the first half step. A setup run recomputes the forces
    first, and ``force`` acts for the whole interval.

    Parameters
    ----------
    force, previous : (n, 3) drag written for this interval and for the last one [N]
    steps : DEM steps per interval
    timestep : DEM time step [s]
    setup : whether the interval's run starts with a setup
    """
    if setup:
        return steps * timestep * force
    return timestep * ((steps - 0.5) * force + 0.5 * previous)


class NonDragForces:
    """Non-drag force to expect on each grain over the next interval [N] (gravity and contacts).

    The mean over the last interval, from the grain's momentum balance over it, m (v_now -
    v_before)/dt - F_drag (contact forces spike over single DEM steps, so the force of the
    last step alone would not do), or the weight of a grain no contact acts on any more
    (``estimate``). Grains seen for the first time (new, or arrived from another rank) get their
    weight in the DEM, m g_DEM (gravity of the DEM, ``coupling.engine.bed.gravity_vector``).

    The velocity of each grain is kept per LIGGGHTS atom id, in arrays that grow with the
    largest id seen (``velocity``, ``seen``: the interval in which it was recorded).

    Parameters
    ----------
    gravity : (3,) gravity acceleration of the DEM [m/s2] (x, y, z)
    """

    def __init__(self, gravity: np.ndarray):
        self.gravity = np.asarray(gravity, dtype=float)
        self.velocity = np.zeros((0, 3))
        self.seen = np.zeros(0, dtype=np.int64)

    @classmethod
    def in_dem(cls, particles: ParticleConfig, fluid: FluidFacts) -> "NonDragForces":
        """With the gravity the DEM applies to the grains (DESIGN 4.1: the submerged weight on
        the added-mass inertia, ``coupling.engine.bed.gravity_vector``)."""
        g_mag, ex, ey = gravity_vector(particles, fluid)
        return cls(np.array([g_mag * ex, g_mag * ey, 0.0]))

    def estimate(self, ids: np.ndarray, velocity: np.ndarray, mass: np.ndarray, drag: np.ndarray,
                 interval_index: int, interval: float, force: np.ndarray | None = None) -> np.ndarray:
        """The non-drag force to expect on the grains ``ids`` over the interval about to start
        (``interval_index``): the mean over the last interval, or the weight of a grain that
        is free of contacts now.

        The mean over the last interval carries the impulse of every contact in it. For a
        grain still in contact (resting, rolling, inside a deposit) that is the best guess of
        the next interval's. For a grain whose contact is over (a rebound from the bed) it is
        not: carried into the next interval's implicit drag (``implicit_in_grain_velocity``:
        the target velocity u_p + dt G/m), it makes that drag act as if the grain's velocity
        had changed by the collision once more, taking back about dt beta/m of the rebound
        (1-3 % of the hop height at 1 ms: README "Drag over an interval"). So a grain on which the engine's force of
        the interval's last step (``force``) is its drag plus its weight, to round-off, gets
        its weight: nothing else acts on it any more.

        Parameters
        ----------
        ids : (n,) atom ids (positive)
        velocity : (n, 3) grain velocity now [m/s]
        mass : (n,) DEM mass [kg]
        drag : (n, 3) drag held over the last interval [N]
        interval_index : the number of the interval about to start; a grain counts as seen
            when it was recorded in interval ``interval_index - 1``
        interval : coupling interval [s]
        force : (n, 3) the engine's force on the grains at the last step of the interval
            (contacts, gravity and the drag hook) [N]; None (unknown, e.g. after atoms were
            created or deleted, which leaves the engine's force rows stale until its next
            setup): the mean over the last interval for every grain seen then

        Returns
        -------
        (n, 3) force [N]; records ``velocity`` as the grains' velocity of this interval.
        """
        top = int(ids.max())
        if self.velocity.shape[0] <= top:
            grow = max(top + 1, 2 * self.velocity.shape[0], 64) - self.velocity.shape[0]
            self.velocity = np.vstack([self.velocity, np.zeros((grow, 3))])
            self.seen = np.concatenate([self.seen, np.full(grow, -1, dtype=np.int64)])
        if native.enabled:  # the same loop compiled (`coupling.kernels.native`)
            return native.non_drag_forces(ids, velocity, mass, drag, force, self.gravity, self.velocity, self.seen,
                                          interval_index, interval, CONTACT_FREE_TOLERANCE)
        # the weight for grains not seen in the last interval and for those no contact acts on
        by_weight = self.seen[ids] != interval_index - 1
        other = (velocity - self.velocity[ids]) * (mass * (1.0 / interval))[:, None]
        other -= drag
        weight = mass[:, None] * self.gravity[None, :]
        if force is not None:
            by_weight |= self.out_of_contact(force, drag, weight)
        if by_weight.any():
            other[by_weight] = weight[by_weight]
        self.velocity[ids] = velocity
        self.seen[ids] = interval_index
        return other

    @staticmethod
    def out_of_contact(force: np.ndarray, drag: np.ndarray, weight: np.ndarray) -> np.ndarray:
        """Which grains no contact acts on: the engine's force ``force`` is their ``drag``
        (the hook, lift included) plus their ``weight`` to round-off (1e-9 of the forces'
        size; a contact ending in the step leaves far more) [bool, (n,)]."""
        rest = force - drag - weight
        scale = np.abs(drag).sum(axis=1) + np.abs(weight).sum(axis=1)
        return np.abs(rest).sum(axis=1) <= CONTACT_FREE_TOLERANCE * scale



class GrainCount:
    """The number of mobile grains expected from one interval to the next, and those lost.

    LIGGGHTS drops atoms that cross a non-periodic boundary (``thermo_modify lost ignore``):
    every grain missing from the expected total is counted as lost.
    """

    def __init__(self):
        self.expected: int | None = None
        self.lost = 0

    def observe(self, total: int, time: float) -> int:
        """The mobile grains now on all ranks; returns how many left since the last call."""
        lost = 0
        if self.expected is not None and total < self.expected:
            lost = self.expected - total
            self.lost += lost
            log.warning("%d grain(s) left the domain at t = %.4f s (%d lost so far)", lost, time, self.lost)
        self.expected = total
        return lost

    def changed(self, n: int) -> None:
        """``n`` grains were created (n > 0) or removed (n < 0) on purpose."""
        if self.expected is not None:
            self.expected += n
