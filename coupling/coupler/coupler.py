"""The coupler: the one object that knows both phases, and owns the order of an interval.

One coupling interval (DESIGN 5), of length dt_c = n_DEM dt_DEM:

1. read the mobile grains from LIGGGHTS (zero-copy views, fetched anew each interval);
2. interpolate U, V, k, eps, nu_t, dU/dy to the grains; draw the turbulent fluctuations;
3. compute the drag F_D = 1/2 rho C_D A_2 d^2 |u_r| u_r, u_r = U + u' - u_p (held over the
   interval implicitly in the grain velocity: ``implicit_drag``), and write it to the drag
   hook;
4. advance LIGGGHTS n_DEM steps;
5. project to the cells: the impulse each grain received from the drag, the grain volumes
   and the particle turbulence source;
6. average the sources in time and advance the fluid by dt_c;
7. record statistics (the callers' business: see ``coupling.driver.statistics``).

Momentum exchange. Velocity Verlet gives the first half-kick of a run with the force of
the previous step: without a setup run, the drag written now acts for (n_DEM - 1/2)
steps and the previous drag for the first half step. The coupler accounts for exactly
that, so the impulse the fluid loses in an interval is the impulse LIGGGHTS gave the
grains, to round-off (the spanwise drag component has no counterpart in the spanwise-
averaged fluid; its mean vanishes by symmetry).

Source averaging. The fluid receives the running average (time constant
``source_window``) of the projected sources, corrected by a zero-sum redistribution so
that the total force it receives in each interval is the instantaneous total: averaged
shape, exact momentum. The correction is spread with the averaged grain volume.

MPI. Each rank handles its own grains; the cell totals (a few hundred numbers) are
summed over the ranks, and every rank advances an identical fluid. Each rank draws the
fluctuations of its grains from its own random stream (seeded with the rank), so that
grains on different ranks are not given the same draws; the held eddy of a grain that
moved to another rank goes with it (``coupling.kernels.handover``).

Overlap (``run.overlap``, serial runs). Steps 5 and 6 use only what steps 1-3 read and
computed, never the engine, so a worker thread does them while LIGGGHTS runs step 4 in
the calling thread (ctypes releases the GIL for the duration of the C call; the switch
interval of the interpreter is lowered so that the calling thread gets the GIL back
within 50 us when LIGGGHTS returns). The fluid fields of the next interpolation are
computed there too. The order of every floating-point operation is that of the
sequential step: the results are bit-identical (``tests/test_coupling.py``). On several
MPI ranks every core runs a rank, and the reductions of step 5 would meet LIGGGHTS'
own on the same communicator, so there the step is sequential.

Timing. ``Coupler.timings`` accumulates the wall time [s] of ``step`` spent in the calling
thread in the DEM (``run N``), in the exchange (reading the grains, interpolation,
fluctuations, drag, and without overlap projection, reduction over the ranks, source
averaging) and in the fluid step; ``Coupler.concurrent_timings`` the exchange and fluid
work of the worker thread. Measured with ``time.perf_counter`` (a few calls per
interval, negligible).
"""

from __future__ import annotations

import logging
import math
import sys
import time as wallclock
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from cfd.config import BedCondition
from cfd.diagnostics import cell_velocity, centre_velocity_gradient
from cfd.loglaw import LogLawFlow
from cfd.solver import FlowModel
from cfd.state import Sources

from coupling.config.case import Case
from coupling.config.settings import FlowKind
from coupling.engine.bed import MOBILE_TYPE, BedFacts, FluidFacts, GranularBed
from coupling.kernels.dispersion import EddyDispersion, particle_turbulence_source
from coupling.kernels.drag import drag_force
from coupling.kernels.exchange import interpolate_stack, project_to_cells, stack_fields
from coupling.kernels.handover import hand_over
from coupling.engine.liggghts import Liggghts

log = logging.getLogger(__name__)


GIL_SWITCH_INTERVAL = 5e-5  # [s] (see Coupler.__init__, run.overlap)


@dataclass
class Exchange:
    """Momentum exchanged over the last interval [N s], summed over all ranks.

    ``particles`` is the impulse LIGGGHTS gave the grains through the drag hook,
    ``fluid`` the impulse the fluid received from the sources (x, y components).
    """

    particles: np.ndarray
    fluid: np.ndarray

    @property
    def relative_error(self) -> float:
        scale = float(np.max(np.abs(self.particles))) or 1.0
        return float(np.max(np.abs(self.particles + self.fluid))) / scale


@dataclass
class GrainSample:
    """The mobile grains of this rank at the start of the last interval (copies).

    Positions in fluid coordinates (y above the fluid bed level).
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
    grain velocity at the end of the interval, u_p + dt (F + G)/m (G: gravity and contacts,
    their mean over the last interval: ``Coupler._other_forces``), the implicit drag is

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
    other : (n, 3) the mean non-drag force on the grains over the last interval [N]
    interval : coupling interval [s]
    """
    speed = np.sqrt(np.einsum("ij,ij->i", u_rel, u_rel))
    magnitude = np.sqrt(np.einsum("ij,ij->i", explicit, explicit))
    ratio = np.divide(interval * magnitude, mass * speed, out=np.zeros_like(speed), where=speed > 0.0)
    return (explicit - ratio[:, None] * other) / (1.0 + ratio[:, None])


class Coupler:
    """Both phases of one case and the exchange between them.

    Parameters
    ----------
    case : Case
        Every setting of the run.
    lmp : Liggghts
        An open LIGGGHTS instance (serial, or on the communicator ``lmp.comm``).
    """

    def __init__(self, case: Case, lmp: Liggghts, restore: dict | None = None):
        """``restore`` (from ``coupling.driver.checkpoint``): ``restart_file``, ``facts`` and
        ``forces`` to read the DEM back instead of building it; the flow is then left
        unsolved, for ``load_state_dict``."""
        self.case = case
        self.lmp = lmp
        self.comm = lmp.comm
        flow = case.flow
        self.dem = GranularBed(lmp, case.particles, case.bed, case.domain, case.dem,
                               FluidFacts(slope=flow.slope, depth=flow.depth, density=flow.density,
                                          gravity=flow.gravity), seed=case.run.seed)
        self.bed_facts: BedFacts = self.dem.build() if restore is None else self.dem.restore(**restore)
        bottom = self.bed_facts.fluid_bottom
        self.grid = case.fluid_grid(y_bottom=bottom)
        self.flow_config = case.flow_config()
        self.rough_wall = self.flow_config.bed is BedCondition.ROUGH_WALL
        if case.coupling.flow is not FlowKind.KEPSILON:
            self.flow = LogLawFlow(self.grid, self.flow_config, still=case.coupling.flow is FlowKind.STILL)
        else:
            self.flow = FlowModel(self.grid, self.flow_config)
            if self.rough_wall and restore is None:
                self.flow.solve_steady()
            elif restore is None:
                # water at rest inside the deposit, the rough-wall log law above its surface:
                # starting from a log law over the whole domain would blow the deposit away
                from cfd.loglaw import log_law_state

                self.flow.set_state(log_law_state(self.grid, self.flow_config))
        d = case.dispersion
        dispersion_seed = case.run.seed + 1000003
        if self.comm is not None and self.comm.Get_size() > 1:
            dispersion_seed = np.random.SeedSequence(dispersion_seed, spawn_key=(self.comm.Get_rank(),))
        self.dispersion = EddyDispersion(dispersion_seed, d)
        self.volumes = self.grid.volumes(case.domain.width)
        self.grain_volume = case.particles.volume
        self.n_steps = case.steps_per_interval
        self.interval = self.n_steps * case.dem.timestep
        shape = (self.grid.ny, self.grid.nx)
        self._avg_force = np.zeros(shape + (2,))
        self._avg_volume = np.zeros(shape)
        self._avg_work = np.zeros(shape)
        self._have_average = False
        self.needs_setup = True
        self.time = 0.0
        self.intervals = 0
        self.exchange = Exchange(np.zeros(2), np.zeros(2))
        self.sample: GrainSample | None = None
        self.concentration = np.zeros(shape)
        self.sources = Sources.zeros(self.grid)
        self._fields = None
        self._dem_time0 = self.lmp.timestep * case.dem.timestep
        # wall time of each part in the calling thread, and the time of the exchange and
        # fluid work that the worker thread did while LIGGGHTS ran (run.overlap)
        self.timings = {"dem": 0.0, "exchange": 0.0, "fluid": 0.0, "hooks": 0.0}
        self.concurrent_timings = {"exchange": 0.0, "fluid": 0.0, "hooks": 0.0}
        self._interval_hooks: list = []
        serial = self.comm is None or self.comm.Get_size() == 1
        self._worker = None
        if case.run.overlap and serial:
            self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="bedload-fluid")
            # This thread needs the GIL back for a few microseconds when LIGGGHTS returns;
            # by default CPython makes a waiting thread wait up to 5 ms for it, longer
            # than the whole fluid step.
            sys.setswitchinterval(min(sys.getswitchinterval(), GIL_SWITCH_INTERVAL))
        self.grains_lost = 0
        self._expected_mobile: int | None = None
        self._prev_velocity = np.zeros((0, 3))
        self._prev_seen = np.zeros(0, dtype=np.int64)
        from coupling.engine.bed import gravity_vector
        self._gravity = gravity_vector(case.particles, self.dem.fluid)

    # -- MPI helpers ---------------------------------------------------------------
    def allreduce(self, array: np.ndarray) -> np.ndarray:
        if self.comm is None:
            return array
        from mpi4py import MPI
        out = np.empty_like(array)
        self.comm.Allreduce(np.ascontiguousarray(array), out, op=MPI.SUM)
        return out

    @property
    def rank(self) -> int:
        return 0 if self.comm is None else self.comm.Get_rank()

    # -- fluid fields at the grains --------------------------------------------------
    def fluid_fields(self) -> dict[str, np.ndarray]:
        """Cell-centred U, V, k, eps, nu_t, dU/dy of the current flow, and C (read-only arrays).

        Computed once per flow state: the coupler computes them right after the fluid
        step (in the overlap with the DEM, see ``run.overlap``), the next interval's
        interpolation only reads them.
        """
        return dict(self._fluid_fields_cached()[0])

    def _fluid_fields_cached(self) -> tuple[dict, list[str], np.ndarray]:
        """The fields of the current state, their names and their stack (m, ny * nx)."""
        s = self.flow.state
        cached = self._fields
        if cached is not None and cached[0] is s and cached[1] is self.concentration:
            return cached[2]
        fields = self._compute_fluid_fields(s)
        names, stack = stack_fields(self.grid, fields)
        stack.setflags(write=False)
        self._fields = (s, self.concentration, (fields, names, stack))
        return self._fields[2]

    def _compute_fluid_fields(self, s) -> dict[str, np.ndarray]:
        U_c, V_c = cell_velocity(s.U, s.V)
        nu_t = self.flow.eddy_viscosity()
        u_star = None
        if self.rough_wall:
            u_star = self.flow.wall_shear_velocity(U_c[0])
        dUdy = centre_velocity_gradient(self.grid, U_c, u_star, self.flow_config.constants.kappa)
        return {"U": U_c, "V": V_c, "k": s.k, "eps": s.eps, "nu_t": nu_t, "dUdy": dUdy,
                "C": self.concentration}

    # -- one interval --------------------------------------------------------------
    def step(self) -> None:
        """Advance both phases by one coupling interval."""
        clock = wallclock.perf_counter
        t_start = clock()
        case, lmp = self.case, self.lmp
        p = case.particles
        rho, nu = case.flow.density, case.flow.viscosity
        types = lmp.atom_array("type")
        mobile = np.flatnonzero(types == MOBILE_TYPE)
        self._count_lost(len(mobile))
        pos = lmp.atom_array("x")[mobile]
        vel = lmp.atom_array("v")[mobile]
        ids = lmp.atom_array("id")[mobile]
        x = pos[:, 0] % case.domain.length_x
        y = pos[:, 1] - self.dem.y_origin
        roughness = self.flow_config.roughness if self.rough_wall else None
        _, names, stack = self._fluid_fields_cached()
        at = interpolate_stack(self.grid, names, stack, x, y, log_law_roughness=roughness)
        if self.comm is not None and self.comm.Get_size() > 1 and case.dispersion.enabled:
            previous = self.sample.ids if self.sample is not None else np.zeros(0, dtype=np.int64)
            top = max(int(ids.max()) if len(ids) else 0, int(previous.max()) if len(previous) else 0)
            hand_over(self.comm, previous, ids, self.dispersion.per_id_state(top))
        if case.dispersion.enabled and len(ids):
            u_f, v_f = self.dispersion.sample(ids, at["k"], at["eps"], at["nu_t"], at["dUdy"], self.interval)
        else:
            u_f = v_f = np.zeros(len(ids))
        u_mean_rel = np.column_stack([at["U"] - vel[:, 0], at["V"] - vel[:, 1], -vel[:, 2]])
        u_rel = u_mean_rel.copy()
        u_rel[:, 0] += u_f
        u_rel[:, 1] += v_f
        voidage = np.clip(1.0 - at["C"], 0.3, 1.0) if p.drag_law == "di_felice" else None
        force = drag_force(u_rel, p.diameter, rho, nu, p.drag_law, voidage)
        drag_view = lmp.fix_array("drag")
        old = drag_view[mobile].copy()
        if case.coupling.drag_integration == "implicit" and len(ids):
            mass = lmp.atom_array("rmass")[mobile]
            force = implicit_drag(force, u_rel, mass, self._other_forces(ids, vel, mass, old), self.interval)
        # the particle turbulence source is needed only for the projection (step 5)
        turbulence = (u_mean_rel[:, :2], u_f, v_f, voidage) \
            if case.coupling.two_way and case.dispersion.enabled and len(ids) else None

        dt = case.dem.timestep
        n = self.n_steps
        if self.needs_setup:
            impulse = n * dt * force
        else:
            impulse = dt * ((n - 0.5) * force + 0.5 * old)
        drag_view[mobile] = force
        self.sample = GrainSample(ids.copy(), x, y, pos[:, 2].copy(), vel[:, 0].copy(), vel[:, 1].copy(),
                                  vel[:, 2].copy(), at["U"] + u_f, at["V"] + v_f, force)

        t_dem = clock()
        setup = self.needs_setup
        self.needs_setup = False
        if self._worker is not None:
            # steps 5-6 use only what was read before the run: the worker thread does them
            # while LIGGGHTS runs the interval here (ctypes releases the GIL during the call)
            post = []
            self._timed_dem_run(n, setup, before_call=lambda: post.append(self._worker.submit(
                self._after_sample, x, y, ids, impulse, turbulence, self.concurrent_timings)))
            post[0].result()
        else:
            self._timed_dem_run(n, setup)
            self._after_sample(x, y, ids, impulse, turbulence, self.timings)
        self.intervals += 1
        self.time = self.intervals * self.interval
        dem_time = self.lmp.timestep * dt - self._dem_time0
        if not math.isclose(dem_time, self.time, rel_tol=1e-9, abs_tol=1e-12):
            raise RuntimeError(f"phase times disagree: DEM {dem_time} s, coupler {self.time} s")
        self.timings["exchange"] += t_dem - t_start

    def _timed_dem_run(self, steps: int, setup: bool, before_call=None) -> None:
        t0 = wallclock.perf_counter()
        self.dem.run(steps, setup=setup, before_call=before_call)
        self.timings["dem"] += wallclock.perf_counter() - t0

    def add_interval_hook(self, hook) -> None:
        """Call ``hook(coupler)`` once per interval, after the fluid step and before ``step``
        returns, with ``coupler.sample`` the grains at the start of the interval.

        With ``run.overlap`` it runs in the worker thread while LIGGGHTS advances the
        interval: it must not touch the engine (statistics of the sample, say).
        """
        self._interval_hooks.append(hook)

    def _after_sample(self, x, y, ids, impulse, turbulence, timings: dict) -> None:
        """Everything of an interval that needs only the sample: steps 5-6 and the hooks."""
        t0 = wallclock.perf_counter()
        if turbulence is None:
            work = np.zeros(len(ids))
        else:
            u_mean_rel, u_f, v_f, voidage = turbulence
            p, flow = self.case.particles, self.case.flow
            work = particle_turbulence_source(u_mean_rel, np.column_stack([u_f, v_f]), p.diameter, flow.density,
                                              flow.viscosity, p.drag_law, voidage)
        timings["exchange"] += wallclock.perf_counter() - t0
        self._exchange_and_fluid(x, y, ids, impulse, work, timings)
        if self._interval_hooks:
            t0 = wallclock.perf_counter()
            for hook in self._interval_hooks:
                hook(self)
            timings["hooks"] += wallclock.perf_counter() - t0

    def _exchange_and_fluid(self, x, y, ids, impulse, work, timings: dict) -> None:
        """DESIGN 5 steps 5-6: project the interval's sources and advance the fluid
        (``timings`` gets the time of each part)."""
        clock = wallclock.perf_counter
        t_exchange = clock()
        case = self.case
        p = case.particles
        rho = case.flow.density
        # grains to cells: impulse over the interval (as a mean force), volumes, work
        per_grain = np.column_stack([impulse[:, 0] / self.interval, impulse[:, 1] / self.interval,
                                     np.full(len(ids), self.grain_volume), work])
        cells = self.allreduce(project_to_cells(self.grid, x, y, per_grain, p.diameter))
        force_cells, volume_cells, work_cells = cells[..., :2], cells[..., 2], cells[..., 3]
        if case.coupling.x_average_sources and self.grid.nx > 1:
            force_cells = np.broadcast_to(force_cells.mean(axis=1, keepdims=True), force_cells.shape).copy()
            volume_cells = np.broadcast_to(volume_cells.mean(axis=1, keepdims=True), volume_cells.shape).copy()
            work_cells = np.broadcast_to(work_cells.mean(axis=1, keepdims=True), work_cells.shape).copy()
        delivered = self._average_sources(force_cells, volume_cells, work_cells)

        particle_impulse = self.allreduce(impulse[:, :2].sum(axis=0))
        C = np.clip(self._avg_volume / self.volumes, 0.0, 0.95)
        self.concentration = C
        if case.coupling.two_way:
            F_fluid = -delivered / self.volumes[..., None]
            S_k = self._avg_work / (rho * (1.0 - C) * self.volumes)
            self.sources = Sources(F_x=F_fluid[..., 0], F_y=F_fluid[..., 1], S_k=S_k, C=C)
        else:
            self.sources = Sources.zeros(self.grid)
        fluid_impulse = np.array([np.sum(self.sources.F_x * self.volumes),
                                  np.sum(self.sources.F_y * self.volumes)]) * self.interval
        if not case.coupling.two_way:
            fluid_impulse = -particle_impulse  # the fluid is held fixed: nothing is exchanged
        self.exchange = Exchange(particle_impulse, fluid_impulse)
        t_fluid = clock()
        self.flow.advance(self.interval, self.sources)
        t_end = clock()
        self._accumulate_budget(rho)
        self._fluid_fields_cached()  # for the next interval's interpolation
        t = timings
        t["fluid"] += t_end - t_fluid
        t["exchange"] += (t_fluid - t_exchange) + (clock() - t_end)

    # -- momentum budget of the fluid column ---------------------------------------------
    def reset_budget(self) -> None:
        """Start a new averaging window of the x-momentum budget of the fluid column."""
        self._budget = {"n": 0, "wall": 0.0, "particles": 0.0, "start": self._column_momentum(),
                        "t0": self.time}

    def _column_momentum(self) -> float:
        """x- and depth-integrated U per unit bed area, averaged along x [m2/s]."""
        return float(np.sum(self.flow.state.U.mean(axis=1) * self.grid.dy))

    def _accumulate_budget(self, rho: float) -> None:
        if not hasattr(self, "_budget"):
            self.reset_budget()
        b = self._budget
        U1 = cell_velocity(self.flow.state.U, self.flow.state.V)[0][0]
        if self.rough_wall:
            u_star = self.flow.wall_shear_velocity(U1)
            b["wall"] += float(np.mean(u_star * np.abs(u_star)))
        b["particles"] += float(np.sum((self.sources.F_x / (rho * (1.0 - self.sources.C))).mean(axis=1)
                                       * self.grid.dy))
        b["n"] += 1

    def momentum_budget(self) -> dict:
        """Time-mean terms of the depth-integrated x-momentum equation since ``reset_budget`` [m2/s2].

        d/dt int U dy = g sin(theta) H - tau_w/rho + int F_x/(rho (1 - C)) dy, with H the height
        of the fluid column; returns each term and the residual, relative to the body force.
        """
        b = self._budget
        n = max(b["n"], 1)
        body = self.flow_config.gravity * self.flow_config.slope * (self.grid.depth - self.grid.y_bottom)
        wall = b["wall"] / n
        particles = b["particles"] / n
        elapsed = self.time - b["t0"]
        tendency = (self._column_momentum() - b["start"]) / elapsed if elapsed > 0 else 0.0
        return {"body": body, "wall": wall, "particles": particles, "tendency": tendency,
                "steady_residual": (body - wall + particles) / body,
                "residual": (body - wall + particles - tendency) / body, "intervals": b["n"]}

    def _average_sources(self, force, volume, work) -> np.ndarray:
        """Running averages of the sources; returns the force to deliver (cell totals, x and y)."""
        window = self.case.coupling.source_window
        a = 1.0 if (window <= 0.0 or not self._have_average) else min(1.0, self.interval / window)
        self._avg_force += a * (force - self._avg_force)
        self._avg_volume += a * (volume - self._avg_volume)
        self._avg_work += a * (work - self._avg_work)
        self._have_average = True
        delivered = self._avg_force.copy()
        missing = force.sum(axis=(0, 1)) - delivered.sum(axis=(0, 1))
        total_volume = self._avg_volume.sum()
        if total_volume > 0.0:
            delivered += missing[None, None, :] * (self._avg_volume / total_volume)[..., None]
        else:
            delivered = force.copy()
        return delivered

    def _other_forces(self, ids: np.ndarray, vel: np.ndarray, mass: np.ndarray, drag: np.ndarray) -> np.ndarray:
        """Mean non-drag force on each grain over the last interval [N] (gravity and contacts).

        From the grain's momentum balance over that interval, m (v_now - v_before)/dt - F_drag;
        contact forces spike over single DEM steps, so the force of the last step alone would
        not do. Grains seen for the first time here (new, or arrived from another rank) get
        their submerged weight.
        """
        top = int(ids.max())
        if self._prev_velocity.shape[0] <= top:
            grow = max(top + 1, 2 * self._prev_velocity.shape[0], 64) - self._prev_velocity.shape[0]
            self._prev_velocity = np.vstack([self._prev_velocity, np.zeros((grow, 3))])
            self._prev_seen = np.concatenate([self._prev_seen, np.full(grow, -1, dtype=np.int64)])
        unseen = self._prev_seen[ids] != self.intervals - 1
        other = (vel - self._prev_velocity[ids]) * (mass * (1.0 / self.interval))[:, None]
        other -= drag
        if unseen.any():
            g_mag, ex, ey = self._gravity
            other[unseen] = mass[unseen, None] * np.array([g_mag * ex, g_mag * ey, 0.0])[None, :]
        self._prev_velocity[ids] = vel
        self._prev_seen[ids] = self.intervals
        return other

    # -- grain supply ----------------------------------------------------------------
    def _count_lost(self, n_local: int) -> None:
        """Grains that left the domain (LIGGGHTS drops atoms that cross a non-periodic
        boundary, ``thermo_modify lost ignore``): count them against the expected number."""
        total = int(self.allreduce(np.array([n_local]))[0]) if self.comm is not None else n_local
        if self._expected_mobile is not None and total < self._expected_mobile:
            lost = self._expected_mobile - total
            self.grains_lost += lost
            log.warning("%d grain(s) left the domain at t = %.4f s (%d lost so far)", lost, self.time,
                        self.grains_lost)
        self._expected_mobile = total

    def add_grains(self, n: int, y_range: tuple[float, float] | None = None) -> int:
        """Create ``n`` mobile grains (``y_range`` in DEM coordinates; default just above the bed)."""
        made = self.dem.add_grains(n, y_range=y_range)
        if made:
            self.needs_setup = True
            if self._expected_mobile is not None:
                self._expected_mobile += made
        return made

    def remove_grains(self, n: int, slowest: bool = False) -> int:
        gone = self.dem.remove_grains(n, slowest=slowest)
        if gone:
            self.needs_setup = True
            if self._expected_mobile is not None:
                self._expected_mobile -= gone
        return gone

    # -- state for checkpoints ---------------------------------------------------------
    def state_dict(self) -> dict:
        """Everything of this rank that the next interval depends on, as plain data
        (copies; the DEM itself goes to a LIGGGHTS restart file: ``coupling.driver.checkpoint``).

        Sources and the momentum exchange are stored as their arrays, the bed generator as
        numpy's PCG64 state dict (str and int); ``load_state_dict`` reads exactly these keys.
        """
        budget = getattr(self, "_budget", None)
        return {"flow": self.flow.state_dict(), "dispersion": self.dispersion.state_dict(),
                "avg_force": self._avg_force.copy(), "avg_volume": self._avg_volume.copy(),
                "avg_work": self._avg_work.copy(), "have_average": bool(self._have_average),
                "time": float(self.time), "intervals": int(self.intervals),
                "dem_rng": self.dem.rng.bit_generator.state,
                "needs_setup": bool(self.needs_setup), "concentration": self.concentration.copy(),
                "sources": {name: np.array(getattr(self.sources, name)) for name in ("F_x", "F_y", "S_k", "C")},
                "exchange": {"particles": np.array(self.exchange.particles), "fluid": np.array(self.exchange.fluid)},
                "dem_time0": float(self._dem_time0),
                "budget": None if budget is None else {"n": int(budget["n"]), **{
                    key: float(budget[key]) for key in ("wall", "particles", "start", "t0")}},
                "grains_lost": int(self.grains_lost),
                "expected_mobile": None if self._expected_mobile is None else int(self._expected_mobile),
                "prev_velocity": self._prev_velocity.copy(), "prev_seen": self._prev_seen.copy()}

    def load_state_dict(self, state: dict) -> None:
        """Continue from a ``state_dict`` of the same case (the keys it writes, no others)."""
        self.flow.load_state_dict(state["flow"])
        self.dispersion.load_state_dict(state["dispersion"])
        self._avg_force = np.array(state["avg_force"])
        self._avg_volume = np.array(state["avg_volume"])
        self._avg_work = np.array(state["avg_work"])
        self._have_average = bool(state["have_average"])
        self.time = float(state["time"])
        self.intervals = int(state["intervals"])
        self.dem.rng.bit_generator.state = state["dem_rng"]
        self.needs_setup = bool(state["needs_setup"])
        self.concentration = np.array(state["concentration"])
        self.sources = Sources(**{name: np.array(state["sources"][name]) for name in ("F_x", "F_y", "S_k", "C")})
        self.exchange = Exchange(np.array(state["exchange"]["particles"]), np.array(state["exchange"]["fluid"]))
        self._dem_time0 = float(state["dem_time0"])
        budget = state["budget"]
        if budget is not None:
            self._budget = {"n": int(budget["n"]), **{key: float(budget[key])
                                                      for key in ("wall", "particles", "start", "t0")}}
        self.grains_lost = int(state["grains_lost"])
        self._prev_velocity = np.array(state["prev_velocity"])
        self._prev_seen = np.array(state["prev_seen"])
        expected = state["expected_mobile"]
        self._expected_mobile = None if expected is None else int(expected)
