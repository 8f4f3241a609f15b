"""The coupler: the one object that knows both phases, and owns the order of an interval.

One coupling interval (DESIGN 5), of length dt_c = n_DEM dt_DEM, is ``Coupler.step``:

1. read the mobile grains from LIGGGHTS (zero-copy views, fetched anew each interval);
2. interpolate U, V, k, eps, nu_t, dU/dy to the grains; draw the turbulent fluctuations;
3. compute each grain's drag coefficient beta_i = |F_D,i| / |u_r,i| at the current relative
   velocity u_r = U + u' - u_p (implicit in the grain velocity: ``grains.implicit_drag``),
   so that its drag is F_i = beta_i (U_i - target_i), linear in the fluid velocity; a grain
   below the crest of a fixed bed sees s_i times the mean velocity at the crest and s_i u'
   (``bed.sheltering``, the roughness-layer profile ``kernels.exchange.sheltering_factor``), and
   its drag is beta_i s_i (U_i - target_i) plus an explicit rest (``kernels.exchange.
   sheltered_drag``), sampled from and returned to the fluid with the stencil of the crest;
5. (two-way) project to the cells with the weights w_i of the projection
   (``kernels.exchange.projection_stencil``): K = sum w_i beta_i / V_cell, K U_p = sum w_i
   beta_i target_i / V_cell, the grain volumes and the particle turbulence source;
6. (two-way) advance the fluid's momentum by dt_c with -K U in its implicit operator
   (``FlowModel.begin_step``); the grains then get the drag of the new fluid velocity,
   gathered with the same weights (the fluid first, DESIGN 5), written to the drag hook;
4. advance LIGGGHTS n_DEM steps; after it, or beside it, what the grains of this interval do
   not see: k and eps of the fluid step (``StepInProgress.complete``) and, in serial runs,
   the particle turbulence source they take; in one-way runs the whole fluid step and the
   grain volumes of 5-6 (the grains do not change the fluid); the momentum budget and the
   exchange record;
7. record statistics (the callers' business: interval hooks, ``coupling.driver.statistics``).

Momentum exchange. Velocity Verlet gives the first half-kick of a run with the force of
the previous step (``grains.interval_impulse``); the fluid's share of the interval's drag is
(n - 1/2)/n of K and the previous drag for the other half step, so the impulse the fluid
equation applied in an interval (``cfd.state.AppliedExchange``, from its own terms) is minus
the impulse LIGGGHTS gave the grains, to round-off, x for the 1DV model (its bed-normal
force goes into the hydrostatic pressure), x and y when nx > 1 (the spanwise drag
component has no counterpart in the spanwise-averaged fluid; its mean vanishes by
symmetry). ``Coupler.exchange`` holds the last interval, ``Coupler.exchange_record`` the run.

The collaborators, each in its own module:

- ``ranks.Ranks``: sums over the MPI ranks. Each rank handles its own grains and draws
  their fluctuations from its own random stream (seeded with the rank); the held eddy of a
  grain that moved to another rank goes with it (``coupling.kernels.handover``); every rank
  advances an identical fluid.
- ``overlap.OverlapWorker`` (``run.overlap``, serial runs): what of an interval uses only
  what steps 1-6 read and computed, never the engine, and what the grains of the interval do
  not see (the rest of step 4 above, the fluid fields of the next interpolation, the
  interval hooks), a worker thread does while LIGGGHTS runs step 4 in the calling thread.
  The order of every floating-point operation is that of the sequential step: the results
  are bit-identical (``tests/test_coupling.py``). On several MPI ranks every core runs a
  rank, and the reductions would meet LIGGGHTS' own on the same communicator, so there the
  step is sequential (and the turbulence source is projected with the other sources: one
  reduction).
- ``timing.Timings``: ``Coupler.timings`` accumulates the wall time [s] of ``step`` spent in
  the calling thread in the DEM (``run N``), in the exchange (reading the grains,
  interpolation, fluctuations, drag, projection, reduction over the ranks, source
  averaging), in the fluid step and in the hooks; ``Coupler.concurrent_timings`` the
  exchange, fluid and hook work of the worker thread.
- ``budget.ColumnBudget``: the x-momentum budget of the fluid column.
- ``fields.FluidFieldCache``: the fluid fields at the cell centres, once per flow state.

A coupler holds a worker thread when it overlaps: close it (``close``, or ``with Coupler(...)
as c``). It does not close the LIGGGHTS instance it was given.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace
from functools import cached_property, partial

import numpy as np

from cfd.config import BedCondition
from cfd.loglaw import LogLawFlow, log_law_state
from cfd.solver import FlowModel
from cfd.state import MAX_SOLID_FRACTION, SOURCE_FIELDS, Sources

from coupling.config.case import Case
from coupling.config.settings import FlowKind
from coupling.coupler.budget import ColumnBudget
from coupling.coupler.fields import FluidFieldCache
from coupling.coupler.grains import GrainCount, GrainSample, NonDragForces, drag_terms, interval_impulse
from coupling.coupler.overlap import OverlapWorker
from coupling.coupler.ranks import Ranks
from coupling.coupler.sources import Exchange, ExchangeRecord, SourceAverage, cell_concentration, x_average
from coupling.coupler.timing import Timings
from coupling.engine.bed import BED_TYPE, MOBILE_TYPE, BedFacts, FluidFacts, GranularBed
from coupling.engine.liggghts import Liggghts
from coupling.kernels.dispersion import EddyDispersion, particle_turbulence_source
from coupling.kernels.drag import DragLaw, law_scale, terminal_velocity_scale
from coupling.kernels.exchange import (ProjectionStencil, column_stencil_geometry, interpolate_stack,
                                      projection_stencil, sheltering_factor, sphere_volume_in_cells)
from coupling.kernels import native
from coupling.kernels.handover import hand_over
from coupling.kernels.lift import shear_lift_force

__all__ = ["Coupler", "Exchange", "GrainSample"]

log = logging.getLogger(__name__)

#: Seed offset of the eddy-dispersion streams from the run's seed.
DISPERSION_SEED_OFFSET = 1000003


@dataclass
class _Grains:
    """The mobile grains of this rank at the start of an interval (step 1)."""

    rows: np.ndarray      # their rows in the engine's arrays
    ids: np.ndarray
    x: np.ndarray         # fluid coordinates [m]
    y: np.ndarray
    position: np.ndarray  # (n, 3) engine coordinates [m]
    velocity: np.ndarray  # (n, 3) [m/s]
    # where the drag samples the fluid [m]: y, or with sheltering the crest for grains below
    # it (the same array object as y when no grain is); its stencil projects the drag
    y_drag: np.ndarray | None = None
    # the engine's drag hook (nlocal, 3), a view fetched once per interval: valid until the
    # DEM runs (no engine command comes between reading the grains and writing their drag)
    hook: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.y_drag is None:
            self.y_drag = self.y


@dataclass
class _Drag:
    """The drag of an interval (step 3) and what steps 5-6 need of it.

    The drag held over the interval is F_i = beta_i (U_i - target_i) + explicit_i with U_i the
    mean fluid velocity at the grain (the new fluid velocity gathered with the projection
    weights when the fluid is two-way, the interpolated one otherwise). Inside the roughness
    layer a grain sees the fraction ``shelter`` s_i of it (``bed.sheltering``): beta_i is then
    the drag coefficient times s_i and explicit_i the rest (``kernels.exchange.sheltered_drag``);
    elsewhere s_i = 1 and explicit_i = 0.
    """

    coefficient: np.ndarray  # (n,) beta_i s_i [kg/s] (implicit in the grain velocity when asked)
    target: np.ndarray       # (n, 3) u_p - u' (+ dt G/m when implicit) [m/s]
    previous: np.ndarray     # (n, 3) drag held over the last interval [N]
    u_mean_rel: np.ndarray   # (n, 3) velocity relative to the mean flow [m/s]
    fluctuation: np.ndarray  # (n, 2) fluctuations (u', v') seen [m/s]
    voidage: np.ndarray | None
    lift: np.ndarray                   # (n,) shear lift along y [N] (zeros unless particles.shear_lift)
    shelter: np.ndarray                # (n,) fraction s_i of the fluid velocity the grain sees [-]
    explicit: np.ndarray               # (n, 3) explicit part of the drag of sheltered grains [N]
    force: np.ndarray | None = None    # (n, 3) drag held over the interval [N]
    impulse: np.ndarray | None = None  # (n, 3) impulse the drag hook gives over the interval [N s]


class Coupler:
    """Both phases of one case and the exchange between them.

    Parameters
    ----------
    case : Case
        Every setting of the run.
    lmp : Liggghts
        An open LIGGGHTS instance (serial, or on the communicator ``lmp.comm``); the caller
        closes it.
    restore : dict, optional
        From ``coupling.driver.checkpoint``: ``restart_file``, ``facts`` and ``forces`` to read
        the DEM back instead of building it; the flow is then left unsolved, for
        ``load_state_dict``.
    """

    def __init__(self, case: Case, lmp: Liggghts, restore: dict | None = None):
        native.check()  # no run on other loops than BEDLOAD_KERNELS asks for
        self.case = case
        self.lmp = lmp
        self.comm = lmp.comm
        self.ranks = Ranks(self.comm)
        self.dem = GranularBed(lmp, case.particles, case.bed, case.domain, case.dem, FluidFacts.of(case.flow),
                               seed=case.run.seed, steps_per_interval=case.steps_per_interval)
        self.bed_facts: BedFacts = self.dem.build() if restore is None else self.dem.restore(**restore)
        self.grid = case.fluid_grid(y_bottom=self.bed_facts.fluid_bottom)
        self.flow_config = case.flow_config()
        self.rough_wall = self.flow_config.bed is BedCondition.ROUGH_WALL
        self.flow = _make_flow(case, self.grid, self.flow_config, solve=restore is None)
        self.dispersion = EddyDispersion(_dispersion_seed(case.run.seed, self.ranks), case.dispersion)
        self.volumes = self.grid.volumes(case.domain.width)
        self._minus_volumes = -self.volumes
        self._rho_volumes = case.flow.density * self.volumes  # rho V_cell [kg], of S_k = work / (rho V_cell)
        self.grain_volume = case.particles.volume
        self.drag_scale = drag_scale(case)
        self.n_steps = case.steps_per_interval
        self.interval = self.n_steps * case.dem.timestep
        shape = (self.grid.ny, self.grid.nx)
        self.source_average = SourceAverage(shape, case.coupling.source_window, self.interval)
        self.needs_setup = True
        self.time = 0.0
        self.intervals = 0
        self.exchange = Exchange(np.zeros(2), None)
        self.exchange_record = ExchangeRecord()
        self.applied = None
        self._step_wall_drag = None  # (state, c) of the fluid step in progress: ``_wall_drag``
        self.frozen_volume = self._frozen_volume()
        self.sample: GrainSample | None = None
        # ids of the grains this rank held at the last interval: whose eddies to hand over
        # (MPI); part of the checkpoint, or a resumed run loses the eddies of the first movers
        self.held_ids = np.zeros(0, dtype=np.int64)
        self.concentration = np.zeros(shape)
        self.sources = Sources.zeros(self.grid)
        self._clear_water = Sources.zeros(self.grid)  # the sources of a one-way run (immutable)
        self.field_cache = FluidFieldCache(self.grid, self.flow, self.flow_config.constants.kappa, self.rough_wall)
        self.budget = ColumnBudget(self.grid, self.flow, self.flow_config.gravity * self.flow_config.slope)
        self._dem_time0 = self.lmp.timestep * case.dem.timestep
        self.timings = Timings(("dem", "exchange", "fluid", "hooks"))
        self.concurrent_timings = Timings(("exchange", "fluid", "hooks"))
        self._interval_hooks: list = []
        self.worker = OverlapWorker() if case.run.overlap and self.ranks.serial else None
        self.grain_count = GrainCount()
        self.non_drag = NonDragForces.in_dem(case.particles, self.dem.fluid)
        self.closed = False

    def _frozen_volume(self) -> np.ndarray:
        """Volume of the frozen bed grains inside the fluid domain, per cell [m3] (DESIGN 3:
        C counts every grain; only where the fluid domain reaches into the bed, an erodible
        bed; the frozen grains do not move, so this is computed once)."""
        if self.grid.y_bottom >= 0.0:
            return np.zeros((self.grid.ny, self.grid.nx))
        bed = self.lmp.atom_array("type") == BED_TYPE
        position = self.lmp.atom_array("x")[bed]
        local = sphere_volume_in_cells(self.grid, position[:, 0] % self.case.domain.length_x,
                                       position[:, 1] - self.dem.y_origin, self.case.particles.diameter)
        return self.ranks.sum(local)

    # -- resources -------------------------------------------------------------------
    def close(self) -> None:
        """Stop the worker thread (if any). The LIGGGHTS instance stays open. Idempotent."""
        if self.worker is not None:
            self.worker.close()
        self.closed = True

    def __enter__(self) -> "Coupler":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- one interval (DESIGN 5) -------------------------------------------------------
    def step(self) -> None:
        """Advance both phases by one coupling interval."""
        if self.closed:
            raise RuntimeError("this coupler is closed")
        with self.timings.timer("exchange"):
            grains = self._read_grains()                           # 1. read
            at = self._interpolate(grains)                         # 2. interpolate
            at_drag = self._interpolate(grains, at)                # 2. ... where the drag samples it
            u_f, v_f = self._fluctuations(grains, at)              # 2. fluctuations
            drag = self._drag(grains, at, at_drag, u_f, v_f)       # 3. drag coefficients
        flow_step = turbulence_source = None
        if self.fluid_first:                                       # 5-6 before 4: the fluid first
            seen, flow_step, turbulence_source = self._advance_fluid_first(grains, drag)
        else:
            seen = np.column_stack([at_drag["U"], at_drag["V"]])
        with self.timings.timer("exchange"):
            self._write_drag(grains, drag, seen)                   # 3. the drag of the new fluid velocity
        side = partial(self._beside_dem, grains, drag, seen, flow_step, turbulence_source)
        self._run_dem(side)                                        # 4. run the DEM; the rest beside or after it
        self._advance_time()

    @property
    def fluid_first(self) -> bool:
        """Whether the grains act on the fluid (two-way k-epsilon): then the fluid advances
        first, with the drag implicit, and the grains get the drag of the new fluid velocity."""
        return self.case.coupling.two_way and isinstance(self.flow, FlowModel)

    def _advance_fluid_first(self, grains: _Grains, drag: _Drag):
        """Steps 5-6 of a two-way interval: project the drag coefficients, advance the fluid's
        momentum with K in its implicit operator (``FlowModel.begin_step``: k and eps, which
        the grains of this interval do not see, are completed beside the DEM). Returns the
        mean fluid velocity (x, y) each grain sees, the new one gathered with the projection
        weights [m/s], shape (n, 2), the step in progress and, in serial runs, what completes
        its sources beside the DEM (``_add_turbulence_source``; None: they are complete)."""
        with self.timings.timer("exchange"):
            work_later = self.worker is not None  # without the worker (MPI): one reduction of all
            weights, drag_weights, a = self._project_sources(grains, drag, work_later=work_later)
        with self.timings.timer("fluid"):
            self._step_wall_drag = self._wall_drag()
            flow_step = self.flow.begin_step(self.interval, self.sources)
        with self.timings.timer("exchange"):
            self.applied = applied = flow_step.exchange
            U, V = applied.U_drag, applied.V_drag
            if self.case.coupling.x_average_sources and self.grid.nx > 1:
                U = np.broadcast_to(U.mean(axis=1, keepdims=True), U.shape)
                V = np.broadcast_to(V.mean(axis=1, keepdims=True), V.shape)
            if self.grid.nx > 1:
                seen = drag_weights.gather(np.stack([U.ravel(), V.ravel()])).T
            else:  # the 1DV fluid has V = 0: every grain sees 0 (+0.0, as the gather of zeros)
                seen = np.zeros((len(grains.ids), 2))
                seen[:, 0] = drag_weights.gather(U.reshape(1, -1))[0]
        turbulence_source = partial(self._add_turbulence_source, grains, drag, weights, a) if work_later else None
        return seen, flow_step, turbulence_source

    def _beside_dem(self, grains: _Grains, drag: _Drag, seen: np.ndarray, flow_step, turbulence_source,
                    timings: Timings) -> None:
        """What of an interval can run beside the DEM, since nothing of it reaches the grains
        of this interval (``timings`` gets the time of each part): in two-way runs the
        particle turbulence source (``turbulence_source``, if left for now) and k and eps of
        the fluid step begun before (``flow_step``), in one-way runs the grain volume and
        the whole fluid step (which the grains do not change); then the momentum budget, the
        impulse the grains receive and the sample of the interval, the fluid fields of the
        next interpolation (and, two-way, the next momentum step's terms of the new state:
        ``FlowModel.momentum_terms``) and the interval hooks."""
        if flow_step is not None:
            S_k = None
            if turbulence_source is not None:
                with timings.timer("exchange"):
                    S_k = turbulence_source()
            with timings.timer("fluid"):
                flow_step.complete(S_k)
            with timings.timer("exchange"):
                self.budget.accumulate(flow_step.exchange, self.sources.C, self.case.flow.density, self.time,
                                       self._step_wall_drag)
        else:
            with timings.timer("exchange"):
                self._project_sources(grains, drag)
            with timings.timer("fluid"):
                wall_drag = self._wall_drag()
                self.flow.advance(self.interval, self.sources)
            with timings.timer("exchange"):
                self.budget.accumulate(None, self.sources.C, self.case.flow.density, self.time, wall_drag)
        with timings.timer("exchange"):
            self._record_exchange(grains, drag, seen)
            self.field_cache.get(self.concentration)  # for the next interval's interpolation
        if flow_step is not None:
            with timings.timer("fluid"):
                self.flow.momentum_terms()  # the next momentum step's terms of this state
        if self._interval_hooks:
            with timings.timer("hooks"):
                for hook in self._interval_hooks:
                    hook(self)

    def _wall_drag(self) -> tuple | None:
        """``(state, c)``: the wall drag coefficient the next fluid step takes from the current
        state (``FlowModel.momentum_terms``, computed once per state), for the momentum budget
        of that step (``ColumnBudget.accumulate``); None for the imposed log law."""
        if not isinstance(self.flow, FlowModel):
            return None
        return self.flow.state, self.flow.momentum_terms()[2]

    # -- steps 1-3 ----------------------------------------------------------------------
    def _read_grains(self) -> _Grains:
        """Step 1: the mobile grains of this rank, in engine and fluid coordinates."""
        lmp = self.lmp
        if native.enabled:  # the loop below and _drag_height's, compiled (``native.read_grains``)
            crest = self.roughness_layer[0] if self._sheltered else None
            rows, ids, x, y, position, velocity, y_drag = native.read_grains(
                lmp.atom_array("type"), lmp.atom_array("x"), lmp.atom_array("v"), lmp.atom_array("id"), MOBILE_TYPE,
                self.case.domain.length_x, self.dem.y_origin, crest)
            self.grain_count.observe(self.ranks.total(len(rows)), self.time)
            return _Grains(rows, ids, x, y, position, velocity, y_drag, lmp.fix_array("drag"))
        rows = (lmp.atom_array("type") == MOBILE_TYPE).nonzero()[0]
        self.grain_count.observe(self.ranks.total(len(rows)), self.time)
        position = lmp.atom_array("x")[rows]
        velocity = lmp.atom_array("v")[rows]
        ids = lmp.atom_array("id")[rows]
        x = position[:, 0] % self.case.domain.length_x
        y = position[:, 1] - self.dem.y_origin
        return _Grains(rows, ids, x, y, position, velocity, self._drag_height(y), lmp.fix_array("drag"))

    def _drag_height(self, y: np.ndarray) -> np.ndarray:
        """Where the drag of grains at heights ``y`` samples the fluid [m]: at the crest for
        grains below it when they are sheltered (their velocity is the crest's times the
        roughness-layer profile, ``_shelter``), else at the grain (``y`` itself)."""
        if not self._sheltered:
            return y
        crest = self.roughness_layer[0]
        return np.maximum(y, crest) if (y < crest).any() else y

    @property
    def _sheltered(self) -> bool:
        """Whether grains below the crest are sheltered (``bed.sheltering`` over a fixed bed)."""
        return self.case.bed.sheltering and self.rough_wall

    def _stencils(self, grains: _Grains):
        """Projection stencils of the grain volume and work (at the grains) and of the drag
        (where it samples the fluid: the same stencil unless grains are sheltered)."""
        d = self.case.particles.diameter
        weights = projection_stencil(self.grid, grains.x, grains.y, d)
        if grains.y_drag is grains.y:
            return weights, weights
        return weights, projection_stencil(self.grid, grains.x, grains.y_drag, d)

    def _interpolate(self, grains: _Grains, at: dict | None = None) -> dict[str, np.ndarray]:
        """Step 2: the fluid fields at the grains (log law in the wall cell over a rough wall);
        given ``at`` (the fields at the grains), those where the drag samples the fluid
        (``at`` itself unless grains are sheltered)."""
        if at is not None and grains.y_drag is grains.y:
            return at
        y = grains.y if at is None else grains.y_drag
        roughness = self.flow_config.roughness if self.rough_wall else None
        _, names, stack = self.field_cache.get(self.concentration)
        return interpolate_stack(self.grid, names, stack, grains.x, y, log_law_roughness=roughness)

    def _fluctuations(self, grains: _Grains, at: dict) -> tuple[np.ndarray, np.ndarray]:
        """Step 2: the turbulent fluctuations (u', v') seen by the grains [m/s]."""
        dispersion = self.case.dispersion
        ids = grains.ids
        if not self.ranks.serial and dispersion.enabled:
            self._hand_over_eddies(ids)
        if dispersion.enabled and len(ids):
            return self.dispersion.sample(ids, at["k"], at["eps"], at["nu_t"], at["dUdy"], self.interval)
        zero = np.zeros(len(ids))
        return zero, zero

    def _hand_over_eddies(self, ids: np.ndarray) -> None:
        """The held eddies of grains that moved to another rank go with them (collective)."""
        previous = self.held_ids
        top = max(int(ids.max()) if len(ids) else 0, int(previous.max()) if len(previous) else 0)
        hand_over(self.comm, previous, ids, self.dispersion.per_id_state(top))
        self.held_ids = np.array(ids, dtype=np.int64)

    def _drag(self, grains: _Grains, at: dict, at_drag: dict, u_f: np.ndarray, v_f: np.ndarray) -> _Drag:
        """Step 3: the drag coefficient beta_i = |F_D,i| / |u_r,i| of each grain at the
        current relative velocity, and the velocity its drag pulls the fluid towards.

        With ``drag_integration = "implicit"`` the drag is implicit in the grain velocity
        (``grains.implicit_in_grain_velocity``): beta becomes beta / (1 + dt beta/m) and the target
        u_p - u' + dt G/m (G the non-drag force expected over the interval: ``NonDragForces.estimate``,
        the last interval's mean, or the weight of a grain no contact acts on any more), so that
        F = beta (U + u' - u_p - dt G/m) / (1 + dt beta/m) is linear in the fluid velocity U.

        ``at`` are the fluid fields at the grains, ``at_drag`` where the drag samples the mean
        flow (``_drag_height``): a sheltered grain below the crest sees s U of the crest and
        s u' of its own height (``_shelter``). The per-grain arithmetic is ``grains.drag_terms``
        (one compiled loop when built); the engine's arrays, the lift and the non-drag force are
        read here.
        """
        p, flow = self.case.particles, self.case.flow
        n = len(grains.ids)
        previous = grains.hook[grains.rows]  # a copy (indexed by rows)
        lift = self._shear_lift(grains, at)
        implicit = None
        if self.case.coupling.drag_integration == "implicit" and n:
            mass = self.lmp.atom_array("rmass")[grains.rows]
            # the engine's force of the last step tells which grains no contact acts on any
            # more; its rows are stale after atoms were created or deleted (until the setup)
            force = None if self.needs_setup else self.lmp.atom_array("f")[grains.rows]
            other = self.non_drag.estimate(grains.ids, grains.velocity, mass, previous, self.intervals, self.interval,
                                           force)
            implicit = (mass, other, lift, self.interval)  # the lift of this interval accelerates the grain too
        sheltering = (grains.y, *self.roughness_layer) if self._sheltered else None
        # the mean flow where the drag samples it (``at_drag`` is ``at`` unless grains are sheltered)
        terms = drag_terms(grains.velocity, u_f, v_f, at_drag["U"], at_drag["V"], at["C"], p.diameter, flow.density,
                           flow.viscosity, p.drag_law, self.drag_scale, sheltering, implicit)
        coefficient, target, u_mean_rel, fluctuation, voidage, shelter, explicit = terms
        return _Drag(coefficient, target, previous, u_mean_rel, fluctuation, voidage, lift, shelter, explicit)

    def _shelter(self, y: np.ndarray) -> np.ndarray | None:
        """The fraction s of the fluid velocity at the crest (the mean flow, sampled there:
        ``_drag_height``) and of the fluctuation at their own height seen by grains at heights
        ``y`` [m] (fluid coordinates) inside the roughness layer of a fixed bed: the
        roughness-layer profile between the measured trough and crest of the frozen layer
        (``kernels.exchange.sheltering_factor``; 1 at and above the crest); None when
        ``bed.sheltering`` is off or the bed is erodible."""
        if not self._sheltered:
            return None
        crest, trough = self.roughness_layer
        return sheltering_factor(y, crest, trough)

    @property
    def roughness_layer(self) -> tuple[float, float]:
        """Crest and trough levels of the frozen layer in fluid coordinates [m] (the trough
        one diameter below the crest for bed facts stored without it)."""
        facts = self.bed_facts
        trough = facts.trough_level
        if not math.isfinite(trough):
            trough = facts.crest_level - self.case.particles.diameter
        return facts.crest_level - self.dem.y_origin, trough - self.dem.y_origin

    def _shear_lift(self, grains: _Grains, at: dict) -> np.ndarray:
        """Step 3: the shear lift along y on each grain [N] (``coupling.kernels.lift``, Wiberg &
        Smith 1985), from the mean streamwise velocity at the grain's top and bottom (the log
        law below the first cell centre over a rough wall); zeros unless
        ``particles.shear_lift``. Its reaction on the fluid is an explicit y force
        (``_set_fluid_sources``)."""
        p = self.case.particles
        n = len(grains.ids)
        if not p.shear_lift or n == 0:
            return np.zeros(n)
        roughness = self.flow_config.roughness if self.rough_wall else None
        _, names, stack = self.field_cache.get(self.concentration)
        column = names.index("U")
        speed = stack[column:column + 1]
        half = 0.5 * p.diameter
        y_top, y_bottom = grains.y + half, grains.y - half
        shelter_top, shelter_bottom = self._shelter(y_top), self._shelter(y_bottom)
        at_top, at_bottom = self._drag_height(y_top), self._drag_height(y_bottom)
        top = interpolate_stack(self.grid, ["U"], speed, grains.x, at_top, log_law_roughness=roughness)["U"]
        bottom = interpolate_stack(self.grid, ["U"], speed, grains.x, at_bottom, log_law_roughness=roughness)["U"]
        if shelter_top is not None:  # the roughness-layer profile at the grain's top and bottom
            top, bottom = top * shelter_top, bottom * shelter_bottom
        return shear_lift_force(top, bottom, grains.velocity[:, 0], p.diameter, self.case.flow.density,
                                p.lift_coefficient)

    def _write_drag(self, grains: _Grains, drag: _Drag, seen: np.ndarray) -> None:
        """Step 3: the drag F_i = beta_i (U_i - target_i) of the mean fluid velocity ``seen``
        (n, 2), plus the shear lift along y, into the engine's drag hook, and the impulse they
        give over the interval."""
        if native.enabled:  # the lines below and interval_impulse's, compiled (``native.write_drag``)
            drag.force, drag.impulse = native.write_drag(seen, drag.target, drag.coefficient, drag.explicit, drag.lift,
                                                         drag.previous, self.n_steps, self.case.dem.timestep,
                                                         self.needs_setup, grains.rows, grains.hook)
            return
        force = np.empty((len(grains.ids), 3))
        # the fluid velocity (seen, 0) less the target (0 - t_z, which is not -t_z for t_z = 0)
        np.subtract(seen, drag.target[:, :2], out=force[:, :2])
        np.subtract(0.0, drag.target[:, 2], out=force[:, 2])
        force *= drag.coefficient[:, None]
        force += drag.explicit
        drag.force = force
        written = force.copy()
        written[:, 1] += drag.lift
        drag.impulse = interval_impulse(written, drag.previous, self.n_steps, self.case.dem.timestep,
                                        self.needs_setup)
        grains.hook[grains.rows] = written

    def _record_exchange(self, grains: _Grains, drag: _Drag, seen: np.ndarray) -> None:
        """The momentum exchanged over the interval (the impulse of the drag written for it
        against what the fluid equation applied) and the sample of the interval
        (``Coupler.sample``)."""
        if native.enabled:  # the per-grain lines below, compiled (``native.record_exchange``)
            u, v, w, z, fluid_u, fluid_v, impulse = native.record_exchange(
                grains.velocity, grains.position, seen, drag.shelter, drag.fluctuation, drag.impulse)
        else:
            u, v, w = grains.velocity.T.copy()  # each component contiguous, in one copy
            z = grains.position[:, 2].copy()
            fluid = seen * drag.shelter[:, None]
            fluid += drag.fluctuation
            fluid_u, fluid_v = fluid.T.copy()
            impulse = drag.impulse[:, :2].sum(axis=0)
        # the grains' arrays are copies of the engine's, and no longer used: the sample takes them
        self.sample = GrainSample(grains.ids, grains.x, grains.y, z, u, v, w, fluid_u, fluid_v, drag.force)
        particle_impulse = self.ranks.sum(impulse)
        if self.fluid_first:
            components = 2 if self.grid.nx > 1 else 1  # the 1DV fluid has no V equation
            if native.enabled:  # AppliedExchange.impulse, compiled (``native.fluid_impulse``)
                fluid_impulse = native.fluid_impulse(self.applied, self.volumes)
            else:
                fluid_impulse = self.applied.impulse(self.volumes)
            self.exchange = Exchange(particle_impulse, fluid_impulse, components)
            self.exchange_record.add(self.exchange)
        else:
            self.exchange = Exchange(particle_impulse, None)

    # -- step 4 ---------------------------------------------------------------------------
    def _run_dem(self, fluid_side) -> None:
        """Step 4, with ``fluid_side(timings)`` (steps 5-6) after it, or beside it in the
        worker thread with ``run.overlap``."""
        setup, self.needs_setup = self.needs_setup, False
        run = partial(self._timed_dem_run, setup)
        if self.worker is None:
            run()
            fluid_side(self.timings)
        else:
            self.worker.run_beside(run, partial(fluid_side, self.concurrent_timings))

    def _timed_dem_run(self, setup: bool, before_call=None) -> None:
        with self.timings.timer("dem"):
            self.dem.run(self.n_steps, setup=setup, before_call=before_call)

    def _advance_time(self) -> None:
        """One interval more; the time of both phases must agree."""
        self.intervals += 1
        self.time = self.intervals * self.interval
        dem_time = self.lmp.timestep * self.case.dem.timestep - self._dem_time0
        if not math.isclose(dem_time, self.time, rel_tol=1e-9, abs_tol=1e-12):
            raise RuntimeError(f"phase times disagree: DEM {dem_time} s, coupler {self.time} s")

    def dem_ran_alone(self, steps: int) -> None:
        """The DEM was advanced ``steps`` steps without the coupler (benchmarks): the fluid
        stood still meanwhile, so the DEM's time origin moves by as much."""
        self._dem_time0 += steps * self.case.dem.timestep

    # -- steps 5-6 ------------------------------------------------------------------------
    def _project_sources(self, grains: _Grains, drag: _Drag, work_later: bool = False):
        """Steps 5-6: the projection stencils (``_stencils``) and the fluid's sources from them
        (``_set_fluid_sources``, which says what ``work_later`` does). Returns the stencils of
        the grains and of their drag and the weight of the interval in the averages. On a grid
        of one column with the compiled loops, two of them do both (``_project_sources_1dv``)."""
        if self._compiled_1dv:
            return self._project_sources_1dv(grains, drag, work_later)
        weights, drag_weights = self._stencils(grains)
        return weights, drag_weights, self._set_fluid_sources(grains, drag, weights, drag_weights, work_later)

    @property
    def _compiled_1dv(self) -> bool:
        """Whether steps 5-6 run in the compiled loops of a grid of one column (``native.enabled``,
        nx = 1, a drag law they have)."""
        return native.enabled and self.grid.nx == 1 and self.case.particles.drag_law in native.LAW_CODES

    def _project_sources_1dv(self, grains: _Grains, drag: _Drag, work_later: bool):
        """``_stencils`` and ``_set_fluid_sources`` on a grid of one column in two compiled loops,
        the same numbers to the bit: ``native.source_cells`` (the stencils, the per-grain
        columns and their projection) before the sum over the ranks, ``native.source_block``
        (the averages, C and the source block) after it."""
        d = self.case.particles.diameter
        two_way = self.fluid_first
        setup = self.needs_setup
        share = 1.0 if setup else (self.n_steps - 0.5) / self.n_steps
        faces, folded, capacity = self._column_geometry
        y_drag = None if grains.y_drag is grains.y else grains.y_drag
        index, weight, drag_index, drag_weight, cells = native.source_cells(
            faces, folded, grains.y, y_drag, d, self.grid.y_bottom, self.grid.depth, capacity, drag.coefficient,
            drag.target, drag.previous, drag.explicit, drag.u_mean_rel, drag.fluctuation, drag.voidage, two_way,
            setup, self._work_kind(len(grains.ids), work_later), share, 0.5 / self.n_steps, self.grain_volume,
            *self._compiled_drag_law, self.drag_scale)
        cells = self.ranks.sum(cells)
        weights = ProjectionStencil(index, weight, self.grid.ny)
        drag_weights = weights if y_drag is None else ProjectionStencil(drag_index, drag_weight, self.grid.ny)
        average = self.source_average
        a = average.weight
        out = native.source_block(cells, two_way, a, average.volume, None if work_later else average.work,
                                  self.frozen_volume, self.volumes, self._minus_volumes, self._rho_volumes,
                                  MAX_SOLID_FRACTION)
        average.started = True  # as add_volume and add_work set it
        if two_way:
            self.concentration = out[3]  # the block's C
            self.sources = Sources.from_block(out)
        else:
            self.concentration = out
            self.sources = self._clear_water
        return weights, drag_weights, a

    @cached_property
    def _compiled_drag_law(self) -> tuple[str, float, float, float]:
        """The drag law as the compiled loops take it (``native.drag_coefficient``): its name,
        constant factor (``drag.law_scale``), C_Dinf and the viscosity nu [m2/s] (once: the
        case does not change)."""
        law, flow = DragLaw.coerce(self.case.particles.drag_law), self.case.flow
        return law.name, law_scale(law, flow.density, flow.viscosity), law.c_d_infinity, flow.viscosity

    @cached_property
    def _column_geometry(self) -> tuple[np.ndarray, np.ndarray, int]:
        """What the compiled stencil loop reads of the grid (``exchange.column_stencil_geometry``;
        once: the grid and the grains' diameter do not change)."""
        return column_stencil_geometry(self.grid, self.case.particles.diameter)

    def _work_fed_back(self, n: int) -> bool:
        """Whether the rate of work of the fluctuating drag of ``n`` grains goes to the fluid
        (two-way coupling, with the eddy dispersion, and grains)."""
        return bool(self.case.coupling.two_way and self.case.dispersion.enabled and n)

    def _work_kind(self, n: int, work_later: bool) -> int:
        """``work`` of the compiled loops of ``_project_sources_1dv``: left for later, zero or computed."""
        if work_later:
            return native.WORK_LATER
        return native.WORK_COMPUTED if self._work_fed_back(n) else native.WORK_ZERO

    def _turbulence_work(self, drag: _Drag, n: int) -> np.ndarray:
        """Rate of work of the fluctuating drag per grain [W] (DESIGN 3; zero when it is not
        fed back to the fluid)."""
        if not self._work_fed_back(n):
            return np.zeros(n)
        p, flow = self.case.particles, self.case.flow
        work = particle_turbulence_source(drag.u_mean_rel[:, :2], drag.fluctuation,
                                          p.diameter, flow.density, flow.viscosity, p.drag_law, drag.voidage)
        return work * self.drag_scale if self.drag_scale != 1.0 else work

    def _set_fluid_sources(self, grains: _Grains, drag: _Drag, weights, drag_weights=None,
                           work_later: bool = False) -> float:
        """Steps 5-6: project to the cells (``weights``, `projection_stencil`) the drag
        coefficients, the grain volume and the rate of work of the fluctuating drag; the
        fluid's sources from them. Returns the weight of the interval in the averages.
        ``drag_weights``: the stencil of the drag terms (K, pulls, kicks) where it is not
        ``weights``, for sheltered grains whose drag samples the fluid at the crest
        (``_drag_height``): the fluid gets their drag where they take it from.

        The drag enters the fluid as K (U_p - U), K = share sum_i w_i beta_i / V_cell and
        K U_p = share sum_i w_i beta_i target_i / V_cell, with share = (n - 1/2)/n and the
        explicit F = -(1/2n) sum_i w_i F_prev,i / V_cell: velocity Verlet's first half-kick
        gives the grains the previous interval's drag F_prev for half a step
        (``grains.interval_impulse``), so that the fluid receives over the interval exactly
        minus the impulse LIGGGHTS gives the grains (share = 1 and no F_prev after a setup).
        The explicit part of the drag of sheltered grains (``_Drag.explicit``, the part of
        beta (s U - t) not proportional to U) enters the explicit force with the same share.
        The shear lift L_i (y only) enters the explicit force: F_y gets -share sum_i w_i L_i
        / V_cell besides the half-kick, whose previous force includes the last interval's
        lift (what the hook held). The 1DV fluid (nx = 1) has no V equation and ignores F_y.
        Grain volume and work are averaged in time (``SourceAverage``); the drag is not.
        ``work_later``: leave the work out (S_k zero for now), for `_add_turbulence_source`
        (serial runs, beside the DEM: only k and eps need it).
        """
        n = len(grains.ids)
        two_way = self.fluid_first
        # the 1DV fluid has no V equation: its y-sources (V_p, F_y) are zero, not projected
        two_d = self.grid.nx > 1
        drag_names = ["K", "pull_x", "pull_y", "kick_x", "kick_y"] if two_d else ["K", "pull_x", "kick_x"]
        names = drag_names + (["volume"] if work_later else ["volume", "work"])
        # the per-grain quantities filled in place, one column each: (n, m), as the projection reads them
        values = np.empty((n, len(names)))
        column = dict(zip(names, values.T))
        if two_way:
            setup = self.needs_setup
            share = 1.0 if setup else (self.n_steps - 0.5) / self.n_steps
            K = np.multiply(share, drag.coefficient, out=column["K"])

            def fill_kick(kick: np.ndarray, component: int, explicit: np.ndarray) -> None:
                """The half-kick of the previous drag (none after a setup) plus ``share`` times the
                explicit force of this interval, of one component."""
                if setup:
                    kick.fill(0.0)
                else:
                    np.multiply(drag.previous[:, component], 0.5 / self.n_steps, out=kick)
                kick += share * explicit

            np.multiply(K, drag.target[:, 0], out=column["pull_x"])
            # the explicit part of the drag of sheltered grains
            fill_kick(column["kick_x"], 0, drag.explicit[:, 0])
            if two_d:
                np.multiply(K, drag.target[:, 1], out=column["pull_y"])
                # the shear lift of this interval (y only) enters the explicit force besides the half-kick
                fill_kick(column["kick_y"], 1, drag.lift + drag.explicit[:, 1])
        else:  # the grains do not act on the fluid: only their volume is projected for C
            values[:, :len(drag_names)] = 0.0
        column["volume"].fill(self.grain_volume)
        if not work_later:
            column["work"][...] = self._turbulence_work(drag, n)
        shape = (self.grid.ny, self.grid.nx, len(names))
        if drag_weights is None or drag_weights is weights:
            projected = weights.project(values)
        else:  # the drag terms with the stencil of the drag, the volume and work with the grains'
            projected = np.empty((shape[0] * shape[1], len(names)))
            of_drag = len(drag_names)
            projected[:, :of_drag] = drag_weights.project(values[:, :of_drag])
            projected[:, of_drag:] = weights.project(values[:, of_drag:])
        cells = self.ranks.sum(projected.reshape(shape))
        if self.case.coupling.x_average_sources and two_d:
            cells = x_average(cells)
        cell = {key: cells[..., c] for c, key in enumerate(names)}
        a = self.source_average.weight
        volume = self.source_average.add_volume(cell["volume"], a)
        work = None if work_later else self.source_average.add_work(cell["work"], a)
        if not two_way:
            self.concentration = cell_concentration(volume + self.frozen_volume, self.volumes)
            self.sources = self._clear_water
            return a
        V = self.volumes
        # the fields filled into one block, in the order of cfd.state.SOURCE_FIELDS; its C is
        # the coupler's concentration too
        block = np.zeros((len(SOURCE_FIELDS),) + V.shape)
        F_x, F_y, S_k, C, K, U_p, V_p = block
        self.concentration = cell_concentration(volume + self.frozen_volume, V, out=C)
        # -kick / V as kick / (-V): the same number (negating either operand negates a quotient, exactly)
        np.divide(cell["kick_x"], self._minus_volumes, out=F_x)
        if two_d:
            np.divide(cell["kick_y"], self._minus_volumes, out=F_y)
        if not work_later:
            np.divide(work, self._rho_volumes, out=S_k)
        np.divide(cell["K"], V, out=K)
        positive = K > 0.0
        np.divide(cell["pull_x"] / V, K, out=U_p, where=positive)
        if two_d:
            np.divide(cell["pull_y"] / V, K, out=V_p, where=positive)
        self.sources = Sources.from_block(block)
        return a

    def _add_turbulence_source(self, grains: _Grains, drag: _Drag, weights, a: float) -> np.ndarray:
        """The work of the fluctuating drag that ``_set_fluid_sources(..., work_later=True)``
        left out, projected and averaged as it would have been there (``a``: the weight it
        returned); sets it in ``sources`` and returns S_k [m2/s3] (serial runs only)."""
        n = len(grains.ids)
        if self._compiled_1dv:  # the same numbers to the bit in one compiled loop
            law, scale, c_d_infinity, viscosity = self._compiled_drag_law
            S_k = native.turbulence_source(weights.index, weights.weight, drag.u_mean_rel, drag.fluctuation,
                                           drag.voidage, self._work_kind(n, work_later=False), law, scale,
                                           self.case.particles.diameter, c_d_infinity, viscosity, self.drag_scale, a,
                                           self.source_average.work, self._rho_volumes)
            self.source_average.started = True  # as add_work sets it
        else:
            cells = weights.project(self._turbulence_work(drag, n)[:, None]).reshape(self.grid.ny, self.grid.nx, 1)
            if self.case.coupling.x_average_sources and self.grid.nx > 1:
                cells = x_average(cells)
            work = self.source_average.add_work(cells[..., 0], a)
            S_k = work / self._rho_volumes
        self.sources = replace(self.sources, S_k=S_k)
        return self.sources.S_k

    def particle_force_x(self) -> np.ndarray:
        """Force per unit mixture volume the grains exerted on the fluid along x in the last
        interval [N/m3], shape (ny, nx): what the fluid equation applied (zero in one-way
        runs, where nothing is exchanged)."""
        if self.applied is None:
            return np.zeros((self.grid.ny, self.grid.nx))
        return self.applied.force_x

    # -- hooks and fields ------------------------------------------------------------------
    def add_interval_hook(self, hook) -> None:
        """Call ``hook(coupler)`` once per interval, after the fluid step and before ``step``
        returns, with ``coupler.sample`` the grains at the start of the interval.

        With ``run.overlap`` it runs in the worker thread while LIGGGHTS advances the
        interval: it must not touch the engine (statistics of the sample, say).
        """
        self._interval_hooks.append(hook)

    def fluid_fields(self) -> dict[str, np.ndarray]:
        """Cell-centred U, V, k, eps, nu_t, dU/dy of the current flow, and C.

        Computed once per flow state (``fields.FluidFieldCache``); do not write into them.
        """
        return dict(self.field_cache.get(self.concentration)[0])

    # -- MPI --------------------------------------------------------------------------------
    def allreduce(self, array: np.ndarray) -> np.ndarray:
        """Element-wise sum over the ranks (``ranks.Ranks.sum``)."""
        return self.ranks.sum(array)

    @property
    def rank(self) -> int:
        return self.ranks.rank

    # -- momentum budget of the fluid column -------------------------------------------------
    def reset_budget(self) -> None:
        """Start a new averaging window of the x-momentum budget of the fluid column."""
        self.budget.reset(self.time)

    def momentum_budget(self) -> dict | None:
        """Time-mean terms of the depth-integrated x-momentum equation since ``reset_budget``
        [m2/s2] (``budget.ColumnBudget.terms``; None before any window)."""
        return self.budget.terms(self.time)

    # -- grain supply -------------------------------------------------------------------------
    @property
    def grains_lost(self) -> int:
        """Grains that left the domain so far (``grains.GrainCount``)."""
        return self.grain_count.lost

    def add_grains(self, n: int, y_range: tuple[float, float] | None = None) -> int:
        """Create ``n`` mobile grains (``y_range`` in DEM coordinates; default just above the bed)."""
        made = self.dem.add_grains(n, y_range=y_range)
        if made:
            self.needs_setup = True
            self.grain_count.changed(made)
        return made

    def remove_grains(self, n: int, slowest: bool = False) -> int:
        """Remove ``n`` mobile grains (the slowest ones, or at random)."""
        gone = self.dem.remove_grains(n, slowest=slowest)
        if gone:
            self.needs_setup = True
            self.grain_count.changed(-gone)
        return gone

    # -- state for checkpoints ---------------------------------------------------------
    def state_dict(self) -> dict:
        """Everything of this rank that the next interval depends on, as plain data
        (copies; the DEM itself goes to a LIGGGHTS restart file: ``coupling.driver.checkpoint``).

        Sources and the momentum exchange are stored as their arrays, the bed generator as
        numpy's PCG64 state dict (str and int); ``load_state_dict`` reads exactly these keys.
        """
        budget = self.budget.window
        average = self.source_average
        return {"flow": self.flow.state_dict(), "dispersion": self.dispersion.state_dict(),
                "avg_volume": average.volume.copy(),
                "avg_work": average.work.copy(), "have_average": bool(average.started),
                "time": float(self.time), "intervals": int(self.intervals),
                "dem_rng": self.dem.rng.bit_generator.state,
                "needs_setup": bool(self.needs_setup), "concentration": self.concentration.copy(),
                "sources": self.sources.to_dict(),
                "exchange": {"particles": np.array(self.exchange.particles),
                             "fluid": None if self.exchange.fluid is None else np.array(self.exchange.fluid),
                             "components": int(self.exchange.components)},
                "exchange_record": self.exchange_record.state_dict(),
                "dem_time0": float(self._dem_time0),
                "budget": None if budget is None else {"n": int(budget["n"]), **{
                    key: float(budget[key]) for key in ("body", "wall", "particles", "start", "t0")}},
                "grains_lost": int(self.grain_count.lost),
                "expected_mobile": None if self.grain_count.expected is None else int(self.grain_count.expected),
                "prev_velocity": self.non_drag.velocity.copy(), "prev_seen": self.non_drag.seen.copy(),
                "held_ids": self.held_ids.copy(), "lid_touching": self.dem.lid_touching.copy()}

    def load_state_dict(self, state: dict) -> None:
        """Continue from a ``state_dict`` of the same case (the keys it writes, no others)."""
        self.flow.load_state_dict(state["flow"])
        self.dispersion.load_state_dict(state["dispersion"])
        average = self.source_average
        average.volume = np.array(state["avg_volume"])
        average.work = np.array(state["avg_work"])
        average.started = bool(state["have_average"])
        self.time = float(state["time"])
        self.intervals = int(state["intervals"])
        self.dem.rng.bit_generator.state = state["dem_rng"]
        self.needs_setup = bool(state["needs_setup"])
        self.concentration = np.array(state["concentration"])
        self.sources = Sources.from_dict(state["sources"])
        exchange = state["exchange"]
        self.exchange = Exchange(np.array(exchange["particles"]),
                                 None if exchange["fluid"] is None else np.array(exchange["fluid"]),
                                 int(exchange["components"]))
        self.exchange_record.load_state_dict(state["exchange_record"])
        self.budget.follow(self.flow.state)
        self._dem_time0 = float(state["dem_time0"])
        budget = state["budget"]
        if budget is not None:
            self.budget.window = {"n": int(budget["n"]), **{key: float(budget[key])
                                                            for key in ("body", "wall", "particles", "start", "t0")}}
        self.grain_count.lost = int(state["grains_lost"])
        self.non_drag.velocity = np.array(state["prev_velocity"])
        self.non_drag.seen = np.array(state["prev_seen"])
        self.held_ids = np.array(state["held_ids"], dtype=np.int64)
        self.dem.lid_touching = np.array(state["lid_touching"], dtype=np.int64)
        expected = state["expected_mobile"]
        self.grain_count.expected = None if expected is None else int(expected)


def _make_flow(case: Case, grid, flow_config, solve: bool):
    """The fluid model of the case; ``solve``: set its initial state (else left for
    ``Coupler.load_state_dict``)."""
    kind = case.coupling.flow
    if kind is not FlowKind.KEPSILON:
        return LogLawFlow(grid, flow_config, still=kind is FlowKind.STILL)
    flow = FlowModel(grid, flow_config)
    if not solve:
        return flow
    if flow_config.bed is BedCondition.ROUGH_WALL:
        flow.solve_steady()
    else:
        # water at rest inside the deposit, the rough-wall log law above its surface:
        # starting from a log law over the whole domain would blow the deposit away
        flow.set_state(log_law_state(grid, flow_config))
    return flow


def drag_scale(case: Case) -> float:
    """Factor on the drag law of ``case``: 1 for spheres, or the factor that makes a single
    grain settle at the measured ``particles.terminal_velocity`` (``terminal_velocity_scale``)."""
    p, flow = case.particles, case.flow
    if not p.terminal_velocity:
        return 1.0
    return terminal_velocity_scale(p.diameter, p.density / flow.density, flow.density, flow.viscosity,
                                   flow.gravity, p.drag_law, p.terminal_velocity)


def _dispersion_seed(seed: int, ranks: Ranks):
    """Seed of this rank's fluctuation stream: grains on different ranks get different draws."""
    base = seed + DISPERSION_SEED_OFFSET
    if ranks.serial:
        return base
    return np.random.SeedSequence(base, spawn_key=(ranks.rank,))
