"""``bedload bench``: what the coupling costs over LIGGGHTS alone, and how it scales.

Measured, for one case (the built-in ``default``, flume condition S1, unless told):

- **coupled**: ``Coupler.step`` per interval, plus what ``bedload run`` does every interval
  (``ParticleStatistics.record``) and on its output schedule (a ``RunFile`` profile record
  every ``output.profile_every``, a particle snapshot every ``output.snapshot_every``);
- **DEM alone**: the same engine, grains and time step over the same window of simulated
  time: the grains put back in the state they had when the coupled block began (position,
  image flags, velocity, spin: ``EngineState``), then ``run N pre no post no`` per
  interval with the drag hook replaying the forces the coupler wrote for that interval,
  and nothing else. Both blocks advance the same grains under the same forces, so the
  engine does the same work in both (the same contacts, the same neighbour-list builds)
  and the ratio is what the coupling costs. (Until 2026-12-20 the engine ran on with the
  last drag held fixed: its grains then moved otherwise than the coupled ones, and at the
  two-way erodible point the engine's own time in the coupled blocks exceeded that of
  the DEM-alone blocks by 3-22 %, more than the coupling's own work costs.)

The two are measured on the same instance, in pairs of blocks of intervals: coupled, then
DEM alone over the same window; the coupled run then continues from the state it reached
(put back in turn). The tangential contact history is not put back (``EngineState``): a
perturbation of the trajectories, not of the cost. Reported:
grain-steps per second (grains = every atom LIGGGHTS holds, the frozen bed included,
since the engine pays for those too; the mobile count is given alongside), the ratio
coupled / DEM-alone of the wall time per grain-step (the median over the adjacent pairs of
blocks, so that a hiccup of this virtual machine during one block does not decide it;
the ratio of the totals and every block's ratio are given beside it), the cost per
grain-step (the median block), and the split of the coupled wall
time between DEM, exchange, fluid, statistics and output (``Coupler.timings`` and timers
around the statistics and output calls). With ``run.overlap`` (serial runs; off by
default) a worker thread does what the grains of the interval do not see while LIGGGHTS runs:
in two-way runs k and eps of the fluid step, the particle turbulence source, the budget and
the exchange record, then the statistics of the interval's sample
(``Coupler.add_interval_hook``); that work is reported apart (on this machine it slows
LIGGGHTS beside it: README "Speed"), as
``concurrent_s``; the split counts only the calling thread (the DEM included), and
``other`` holds what it waited for the worker beyond the DEM.

Scaling: the cost per grain-step of coupled and DEM-alone runs on erodible beds of about
1 000, 10 000 and 50 000 grains (collision model, three layers on the frozen layer, the
domain enlarged to hold the grains), and the speed-up of ``ranks`` MPI ranks over one on
a 20 000-grain bed. A point of fewer than 10 000 grains runs the grain-steps of 10 000 in
the plan's time (1.2 s of simulated time at 1 000 grains, 1 200 intervals, against 0.12 s at
10 000 and more): its blocks last seconds of wall time, not a few hundredths, so that one
hiccup of the machine does not decide its ratio. Each point runs in its own process
(``python -m coupling.tools.bench worker SPEC``, under ``mpirun`` for the parallel one), so
that its peak resident memory (``getrusage``, ``ru_maxrss``) is its own. The machine's state
(cores, load average before and after) goes with the figures: the benchmark shares the
machine.

The 2-rank speed-up is measured in turns (``run_worker_pair``): the 1-rank and the 2-rank
worker are started together, and once both are built they run their pairs of blocks one
worker at a time, A B B A A B B A ..., each waiting (asleep) while the other runs; the
speed-up of each pair of turns compares two stretches of the machine's time seconds apart.
It is the median over the pairs of turns of every round, with a distribution-free 95 %
interval (``median_interval``), each round's median beside it (``coupled_speedup_repeats``).
Until 2026-12-21 the two workers ran one after the other, minutes apart, and the speed-up
was the ratio of their totals: this machine's speed wanders by 10-20 % over seconds to
minutes, and three such rounds gave 1.70-2.18x for the same code (README, Speed).

Repeats (``bedload bench --repeat N``, ``run_bench(repeat=N)``): every point runs N times,
each in its own process, the points in turn (all once, then all again), and reports the run
of median coupled/DEM with every run's figure beside it (``coupled_over_dem_repeats``; the
2-rank speed-up: one pair of workers in turns per round): on this virtual machine one run of
a point differs from the next by up to 15 % in coupled/DEM (README, Speed).

Two-way erodible point (``two_way_erodible``): the sheet-flow setting of issue 11, an
erodible bed of about 2 500 grains (collision model, three deposited layers) under the
two-way k-epsilon flow (``coupling.flow = "kepsilon"``) at E3's slope (tau* ~ 0.175), with
the Di Felice drag law of the built-in erodible cases (the semi-implicit drag keeps it
stable inside the deposit), coupled against DEM alone as the other points.

The scaling points keep the reference drag law they had when the drag was explicit (with
the Di Felice voidage factor the explicit drag, held over a 1 ms interval, blew up inside
the deposit within a few intervals), so that their figures compare with the earlier ones;
the cost of a step does not depend on the drag law.
"""

from __future__ import annotations

import json
import logging
import math
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time as wallclock
from pathlib import Path

import numpy as np

from coupling.config.packing import DEPOSIT_LAYER_FILL, HEX_MONOLAYER
from coupling.config.settings import BedKind
from coupling.kernels import native

log = logging.getLogger(__name__)

FROZEN_PER_AREA = 0.975  # frozen grains per d^2 of bed area left by the bed builder (measured)
BUILD_YIELD = 0.88  # grains built / grains predicted from the nominal counts (measured, 1e3-5e4 grains)
DEPOSIT_LAYERS = 3
SCALING_GRAINS = (1_000, 10_000, 50_000)
RANKS_GRAINS = 23_000  # comfortably above 20 000 after the builder's yield

# simulated time of each measurement [s] and the settling time of the erodible beds [s]
# (``equal_work_grains``: a point of fewer grains runs the grain-steps of that many in
# ``scaling_time``, so that its blocks are not a few hundredths of a second of wall time, where
# one hiccup of the virtual machine decides the figure; 0: every point runs ``scaling_time``)
# (``ranks_blocks``: the 2-rank point's pairs of blocks, each a turn of ``run_worker_pair``)
# (``blocks``: the other points' pairs of blocks, 24 since 2026-12-21: the median of more,
# shorter pairs spreads less from run to run on this machine, whose speed moves within
# seconds; three runs of the default point gave 1.047-1.139 with 6 pairs, 1.063-1.095 with
# 24, README "Speed")
FULL = {"default_time": 2.0, "scaling_time": 0.12, "ranks_time": 0.1, "settle_time": 0.04, "blocks": 24,
        "ranks_blocks": 12, "equal_work_grains": 10_000}
QUICK = {"default_time": 0.02, "scaling_time": 0.01, "ranks_time": 0.01, "settle_time": 0.01, "blocks": 2,
         "ranks_blocks": 4, "equal_work_grains": 0}
QUICK_SCALING_GRAINS = (300, 600)
QUICK_RANKS_GRAINS = 600
TWO_WAY_ERODIBLE_GRAINS = 2_500
QUICK_TWO_WAY_ERODIBLE_GRAINS = 600
TWO_WAY_ERODIBLE_SLOPE = 0.035  # E3's

TARGETS = {"coupled_over_dem_default": 1.1, "coupled_over_dem_10k": 1.1, "coupled_over_dem_max": 1.1,
           "scaling_flatness": 1.3, "ranks_speedup": 1.8, "s1_20s_wall": 300.0, "peak_memory_mib_50k": 2048.0}
POINT_KEYS = ("grains", "mobile_grains", "dem_us_per_grain_step", "coupled_us_per_grain_step", "coupled_over_dem",
              "coupled_over_dem_total", "dem_grain_steps_per_s", "coupled_grain_steps_per_s", "time_split",
              "concurrent_s", "peak_memory_mib", "build_wall_s", "sim_time", "load_average")


# -- cases ----------------------------------------------------------------------------------
def erodible_case(grains: int, settle_time: float, seed: int = 1):
    """An erodible-bed collision-model case holding about ``grains`` grains in all.

    E1's flow (i_b = 0.01, h = 0.04 m) over three deposited layers of 5 mm grains on the
    frozen layer; the bed area is chosen for the grain count (about 3.4 grains per d^2). The
    contacts are those of the built-in erodible cases (read from E1: E = 5 MPa, DEM step
    2e-5 s), not the default 1 GPa of the fixed-bed cases.
    """
    from coupling.config.case import Case
    from coupling.tools.common import resolve_case

    erodible = resolve_case("E1")

    d = 0.005
    per_area = BUILD_YIELD * (FROZEN_PER_AREA + DEPOSIT_LAYERS * DEPOSIT_LAYER_FILL * HEX_MONOLAYER) / d ** 2
    area = grains / per_area
    width = min(max(math.sqrt(area / 4.0), 0.03), 0.15)
    length = max(area / width, 4 * d)
    return Case().replace(
        name=f"erodible-{grains}",
        flow={"slope": 0.01, "depth": 0.04},
        domain={"length_x": round(length, 6), "width": round(width, 6)},
        particles={"diameter": d, "model": "collision", "drag_law": "reference",
                   "youngs_modulus": erodible.particles.youngs_modulus},
        dem={"timestep": erodible.dem.timestep},
        # the settled frozen layer: the random dense one is refused beyond 1 500 grains
        # (coupling.config.monolayer.MAX_RANDOM_DENSE_GRAINS), which the 1e4- and 5e4-grain
        # points exceed, and FROZEN_PER_AREA was measured on it
        bed={"kind": "erodible", "erodible_layers": DEPOSIT_LAYERS, "settle_time": settle_time,
             "layout": "settled"},
        supply={"q_s": 0.0},
        run={"seed": seed})


def two_way_erodible_case(grains: int, settle_time: float, seed: int = 1):
    """The two-way erodible point: `erodible_case` at E3's slope, with the Di Felice drag of
    the built-in erodible cases, on the two-way k-epsilon flow."""
    return erodible_case(grains, settle_time, seed).replace(
        name=f"two-way-erodible-{grains}", flow={"slope": TWO_WAY_ERODIBLE_SLOPE},
        particles={"drag_law": "di_felice"}, coupling={"flow": "kepsilon", "two_way": True})


def quick_case():
    """The tiny configuration of ``--quick``: the default case on a 4 cm x 3 cm bed."""
    from coupling.tools.common import resolve_case

    return resolve_case("default").replace(name="default-quick", domain={"length_x": 0.04, "width": 0.03},
                                           bed={"settle_time": 0.02})


# -- one measurement (in this process) ------------------------------------------------------
def measure(case, sim_time: float, blocks: int = 4, comm=None, workdir: Path | None = None,
            gate: "Gate | None" = None) -> dict:
    """DEM-alone and coupled cost of ``case`` over ``sim_time`` simulated seconds of each.

    Collective under MPI (every rank calls it; a block's wall time is that of the slowest
    rank, the other figures rank 0's). With a ``gate`` (``run_worker_pair``) the worker
    says when it is ready to measure and runs each pair of blocks (coupled, then DEM alone)
    only when the gate gives it its turn, so that two workers take turns on the machine.
    """
    from coupling.coupler.coupler import Coupler
    from coupling.engine.liggghts import Liggghts
    from coupling.driver.output import RunFile
    from coupling.driver.run import particle_statistics
    from coupling.driver.supply import initial_grain_count

    rank = 0 if comm is None else comm.Get_rank()
    clock = wallclock.perf_counter
    own_dir = workdir is None
    # (with a directory of its own, each rank makes and removes one: its log and screen files)
    workdir = Path(tempfile.mkdtemp(prefix="bedload-bench-")) if own_dir else Path(workdir)
    try:
        t_build = clock()
        with Liggghts(workdir / f"liggghts.{rank}.log", comm=comm, journal=workdir / f"journal.{rank}.in") as lmp, \
                Coupler(case, lmp) as c:
            if case.bed.kind is BedKind.FIXED:
                U_c = c.fluid_fields()["U"]
                n0 = case.supply.initial_grains or initial_grain_count(
                    case.supply.q_s, case.domain.length_x * case.domain.width, case.particles.volume,
                    0.6 * float(np.mean(U_c)))
                c.add_grains(n0)
            stats = particle_statistics(case, c)
            out = RunFile(workdir / "run.h5") if rank == 0 else None
            last_q = [0.0]
            recording = [False]

            def record(cc) -> None:  # as bedload run's interval hook (Run._record_sample)
                s = cc.sample
                last_q[0] = q = float(cc.allreduce(np.array([stats.transport_rate(s.u)]))[0])
                if recording[0]:
                    stats.record(s.ids, s.x, s.y, s.u, s.v, q, concentration_profile=cc.concentration.mean(axis=1),
                                 comm=comm)

            c.add_interval_hook(record)
            build_wall = clock() - t_build
            for _ in range(5):  # setup run, drag in the hook, grains under way
                c.step()
            natoms = lmp.natoms
            n_mobile = c.dem.mobile_count()
            steps = c.n_steps
            per_block = max(1, int(round(sim_time / c.interval / blocks)))
            profile_every = max(1, int(round(case.output.profile_every / c.interval)))
            snapshot_every = max(1, int(round(case.output.snapshot_every / c.interval)))
            c.timings.reset()
            c.concurrent_timings.reset()
            recording[0] = True
            output_wall = 0.0
            dem_blocks: list[float] = []
            coupled_blocks: list[float] = []
            spans: list[list[float]] = []  # each pair of blocks' start and end, seconds since the epoch
            snapshots = 0

            def coupled_block() -> tuple[float, float, list[np.ndarray]]:
                """The coupled intervals of a block: their wall time (output included) and
                the drag hook's forces each interval wrote, by atom id (untimed)."""
                nonlocal snapshots
                wall = output_s = 0.0
                forces = []
                for _ in range(per_block):
                    t0 = clock()
                    c.step()
                    to = clock()
                    if c.intervals % profile_every == 0:
                        _record_profile(c, out, last_q[0])
                    if c.intervals % snapshot_every == 0:
                        _snapshot(c, out, snapshots, comm)
                        snapshots += 1
                    t1 = clock()
                    output_s += t1 - to
                    wall += t1 - t0
                    forces.append(by_id(lmp, lmp.fix_array("drag"), comm))
                return _max_over_ranks(wall, comm), output_s, forces

            # each pair of blocks covers one window of simulated time twice: coupled, then
            # the engine alone from the same start under the same drag forces, so that both
            # advance the same grains in the same state (the bed eroding, the grains
            # accelerating) and differ only by what the coupling does; the coupled run then
            # continues from the state it reached
            if gate is not None:
                gate.ready()
            for k in range(blocks):
                if gate is not None:
                    gate.wait(k)
                began = wallclock.time()
                start = EngineState(lmp, comm)
                wall, output_s, forces = coupled_block()
                coupled_blocks.append(wall)
                output_wall += output_s
                end = EngineState(lmp, comm)
                dem_blocks.append(_max_over_ranks(replay(c, start, forces, comm), comm))
                end.restore(lmp)
                c.dem.run(0, setup=True)
                c.dem_ran_alone(per_block * steps)  # the fluid stood still meanwhile
                spans.append([began, wallclock.time()])
                if gate is not None:
                    gate.done(k)
            dem_wall, coupled_wall = sum(dem_blocks), sum(coupled_blocks)
            if out is not None:
                out.close()
            intervals = blocks * per_block
            grain_steps = natoms * steps * intervals
            timings = dict(c.timings)
            concurrent = {"exchange": c.concurrent_timings["exchange"], "fluid": c.concurrent_timings["fluid"],
                          "statistics": c.concurrent_timings["hooks"]}
        split = {"dem": timings["dem"], "exchange": timings["exchange"], "fluid": timings["fluid"],
                 "statistics": timings["hooks"], "output": output_wall}
        accounted = sum(split.values())
        split["other"] = max(coupled_wall - accounted, 0.0)
        return {
            "case": case.name, "model": case.particles.model, "bed": case.bed.kind, "kernels": native.kernels(),
            "grains": int(natoms), "mobile_grains": int(n_mobile),
            "ranks": 1 if comm is None else comm.Get_size(),
            "dem_steps_per_interval": steps, "intervals": intervals, "sim_time": intervals * c.interval,
            "build_wall_s": build_wall,
            "dem_wall_s": dem_wall, "coupled_wall_s": coupled_wall,
            "dem_grain_steps_per_s": grain_steps / dem_wall,
            "coupled_grain_steps_per_s": grain_steps / coupled_wall,
            "dem_mobile_grain_steps_per_s": n_mobile * steps * intervals / dem_wall,
            # the median over the adjacent pairs of blocks: a hiccup of the (virtual) machine
            # during one block does not decide the figure; the ratio of the totals beside it
            "coupled_over_dem": float(np.median(np.array(coupled_blocks) / np.array(dem_blocks))),
            "coupled_over_dem_total": coupled_wall / dem_wall,
            "block_ratios": [c / d for c, d in zip(coupled_blocks, dem_blocks)],
            "coupled_block_walls_s": coupled_blocks, "dem_block_walls_s": dem_blocks,
            "block_grain_steps": natoms * steps * per_block, "block_spans": spans,
            # per grain-step: the median block, for the same reason
            "dem_us_per_grain_step": 1e6 * float(np.median(dem_blocks)) * blocks / grain_steps,
            "coupled_us_per_grain_step": 1e6 * float(np.median(coupled_blocks)) * blocks / grain_steps,
            "coupled_wall_per_sim_s": coupled_wall / (intervals * c.interval),
            "time_split_s": split,
            "time_split": {k: v / coupled_wall for k, v in split.items()},
            "concurrent_s": concurrent,
            "peak_memory_mib": peak_memory_mib(),
            "load_average": list(os.getloadavg()),
        }
    finally:
        if own_dir:
            shutil.rmtree(workdir, ignore_errors=True)


def by_id(lmp, values: np.ndarray, comm=None) -> np.ndarray:
    """A per-atom array of this rank's atoms (rows in the engine's local order) as a table
    indexed by atom id holding every rank's atoms (row 0 unused)."""
    ids = lmp.atom_array("id")
    if comm is not None:
        ids = np.concatenate(comm.allgather(ids))
        values = np.concatenate(comm.allgather(np.asarray(values)))
    table = np.zeros((int(ids.max()) + 1,) + values.shape[1:], dtype=values.dtype)
    table[ids] = values
    return table


def replay(c, start: "EngineState", forces: list[np.ndarray], comm=None) -> float:
    """The engine alone over a coupled block's window: the grains put back in ``start``,
    then one ``run`` per interval with the drag hook holding that interval's forces
    (``forces``: the tables ``by_id`` took of the hook after each coupled interval).
    Returns this rank's wall time of the engine's runs [s]."""
    lmp = c.lmp
    start.restore(lmp)
    c.dem.run(0, setup=True)  # neighbour lists and forces of the restored state
    wall = 0.0
    for table in forces:
        lmp.fix_array("drag")[:] = table[lmp.atom_array("id")]
        _barrier(comm)
        t0 = wallclock.perf_counter()
        c.dem.run(c.n_steps)
        wall += wallclock.perf_counter() - t0
    return wall


class EngineState:
    """The grains' state in the engine -- position, image flags, velocity, spin -- and the
    drag hook's forces, by atom id, taken on every rank (collective), to be put back with
    ``restore``. Put back, every atom is where it was, but on the rank that holds it now:
    the next run must do its setup (``run 0 pre yes``), which sends atoms to their rank
    and rebuilds the neighbour lists. The tangential contact history is not kept (the
    engine holds it in its neighbour structures): contacts that last over the restore
    start their tangential spring afresh."""

    FIELDS = ("x", "image", "v", "omega")

    def __init__(self, lmp, comm=None):
        self.tables = {name: by_id(lmp, lmp.atom_array(name), comm) for name in self.FIELDS}
        self.drag = by_id(lmp, lmp.fix_array("drag"), comm)

    def restore(self, lmp) -> None:
        ids = lmp.atom_array("id").copy()
        for name, table in self.tables.items():
            lmp.atom_array(name)[:] = table[ids]
        lmp.fix_array("drag")[:] = self.drag[ids]


def _max_over_ranks(seconds: float, comm) -> float:
    """The wall time of the slowest rank (each rank timed its own part)."""
    return seconds if comm is None else comm.allreduce(seconds, op=_mpi_max())


def _mpi_max():
    from mpi4py import MPI
    return MPI.MAX


def _barrier(comm) -> None:
    if comm is not None:
        comm.Barrier()


def _record_profile(c, out, q: float) -> None:
    """The profile record ``bedload run`` writes (fluid profiles, x-averaged), rank 0 only."""
    if out is None:
        return
    st = c.flow.state
    fields = c.fluid_fields()
    out.append("profiles", {"time": c.time, "U": fields["U"].mean(axis=1), "V": fields["V"].mean(axis=1),
                            "k": st.k.mean(axis=1), "eps": st.eps.mean(axis=1),
                            "nu_t": fields["nu_t"].mean(axis=1),
                            "reynolds_stress": (fields["nu_t"] * fields["dUdy"]).mean(axis=1),
                            "C": c.sources.C.mean(axis=1), "F_x": c.particle_force_x().mean(axis=1),
                            "S_k": c.sources.S_k.mean(axis=1), "q_s": q})


def _snapshot(c, out, index: int, comm) -> None:
    s = c.sample
    arrays = {k: getattr(s, k) for k in ("ids", "x", "y", "z", "u", "v", "w")}
    if comm is not None:
        parts = {k: comm.gather(v, root=0) for k, v in arrays.items()}
        arrays = {k: np.concatenate(v) for k, v in parts.items()} if comm.Get_rank() == 0 else None
    if out is not None:
        out.write_particles(index, c.time, arrays)


def peak_memory_mib() -> float:
    """Peak resident memory of this process [MiB] (``ru_maxrss`` is in KiB on Linux)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


# -- workers (separate processes) -----------------------------------------------------------
def _case_from_spec(spec: dict):
    """The case of a worker's spec; its optional key ``overlap`` (true or false) sets
    ``run.overlap`` (to measure the run both ways)."""
    case = _spec_case(spec)
    if "overlap" in spec:
        if not isinstance(spec["overlap"], bool):
            raise ValueError(f"bench spec overlap = {spec['overlap']!r} is not allowed: must be true or false")
        case = case.replace(run={"overlap": spec["overlap"]})
    return case


def _spec_case(spec: dict):
    if spec["kind"] == "erodible":
        return erodible_case(int(spec["grains"]), float(spec["settle_time"]))
    if spec["kind"] == "two_way_erodible":
        return two_way_erodible_case(int(spec["grains"]), float(spec["settle_time"]))
    if spec["kind"] == "quick":
        return quick_case()
    from coupling.tools.common import resolve_case
    return resolve_case(spec["case"])


def worker_main(argv: list[str]) -> int:
    """``python -m coupling.tools.bench worker SPEC_JSON``: one measurement; rank 0 prints its JSON."""
    spec = json.loads(argv[0])
    from coupling.tools.common import mpi_comm

    comm = mpi_comm()
    logging.basicConfig(level=logging.WARNING)
    gate = None
    if "turns" in spec:
        if spec.get("role") not in ROLES:
            raise ValueError(f"bench spec role = {spec.get('role')!r} is not allowed: must be one of {ROLES}")
        gate = Gate(Path(spec["turns"]), spec["role"], comm)
    result = measure(_case_from_spec(spec), float(spec["sim_time"]), int(spec["blocks"]), comm=comm, gate=gate)
    if comm is not None:
        from mpi4py import MPI
        result["peak_memory_mib_ranks"] = comm.gather(result["peak_memory_mib"], root=0)
        result["peak_memory_mib"] = comm.allreduce(result["peak_memory_mib"], op=MPI.SUM)
    if comm is None or comm.Get_rank() == 0:
        sys.stdout.write(json.dumps(result) + "\n")
        sys.stdout.flush()
    return 0


ROOT = Path(__file__).resolve().parents[2]


def _worker_command(spec: dict, ranks: int) -> tuple[list[str], dict]:
    """The command line and environment of a worker of ``spec`` on ``ranks`` ranks."""
    from coupling.tools.doctor import mpi_env

    cmd = [sys.executable, "-m", "coupling.tools.bench", "worker", json.dumps(spec)]
    env = mpi_env()
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    if ranks > 1:
        mpirun = shutil.which("mpirun")
        if mpirun is None:
            raise RuntimeError("the ranks speed-up needs mpirun (apt-get install openmpi-bin) and mpi4py")
        env.setdefault("OMPI_MCA_rmaps_base_oversubscribe", "1")
        cmd = [mpirun, "-np", str(ranks)] + cmd
    return cmd, env


def _worker_result(spec: dict, ranks: int, returncode: int, stdout: str, stderr: str) -> dict:
    """The figures a worker printed (its last JSON line), or why it gave none."""
    lines = [ln for ln in stdout.splitlines() if ln.startswith("{")]
    if returncode != 0 or not lines:
        tail = (stderr or stdout).strip().splitlines()[-5:]
        raise RuntimeError(f"benchmark worker {spec} on {ranks} rank(s) failed (exit {returncode}): "
                           + " | ".join(tail))
    return json.loads(lines[-1])


def run_worker(spec: dict, ranks: int = 1, timeout: float = 1800.0) -> dict:
    """Run one measurement in a child process (under ``mpirun -np ranks`` when ranks > 1)."""
    cmd, env = _worker_command(spec, ranks)
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    return _worker_result(spec, ranks, done.returncode, done.stdout, done.stderr)


# -- turns: the 2-rank speed-up measured on one stretch of the machine's time ----------------
ROLES = ("serial", "parallel")


def _signal(path: Path) -> None:
    """Make the empty file ``path`` at once (written aside, then renamed into place)."""
    aside = path.with_name(path.name + ".part")
    aside.write_bytes(b"")
    os.replace(aside, path)


class Gate:
    """A worker's side of the turns of ``run_worker_pair``, through files in a directory the
    parent made: the worker makes ``<role>.ready`` once it is built and warmed up, runs its
    pair of blocks k only once ``<role>.go.<k>`` exists, and makes ``<role>.done.<k>`` after
    it. Every rank waits by looking for the file and sleeping ``POLL_S``, so that a worker
    waiting for its turn takes no core (a wait inside MPI would spin on one). ``POLL_S`` is
    long enough that the sleepers (and the parent, which looks for the files as often) wake
    20 times a second, not hundreds: each wake takes a core from a rank of the worker whose
    turn it is for a moment; the wait itself is not timed."""

    POLL_S = 0.05

    def __init__(self, directory: Path, role: str, comm=None):
        self.directory, self.role, self.comm = Path(directory), role, comm

    def ready(self) -> None:
        self._say(f"{self.role}.ready")

    def wait(self, k: int) -> None:
        path = self.directory / f"{self.role}.go.{k}"
        while not path.exists():
            wallclock.sleep(self.POLL_S)
        _barrier(self.comm)

    def done(self, k: int) -> None:
        self._say(f"{self.role}.done.{k}")

    def _say(self, name: str) -> None:
        _barrier(self.comm)  # every rank is through the block before the other worker starts
        if self.comm is None or self.comm.Get_rank() == 0:
            _signal(self.directory / name)


def turn_order(blocks: int) -> list[tuple[int, str]]:
    """The turns of ``run_worker_pair``: (pair of blocks, role) in the order run, serial and
    parallel alternating as A B B A A B B A ..., so that a drift of the machine's speed
    that is linear over two pairs of turns falls on both alike."""
    return [(k, role) for k in range(blocks) for role in (ROLES if k % 2 == 0 else ROLES[::-1])]


def run_worker_pair(spec: dict, ranks: int, timeout: float = 1800.0) -> tuple[dict, dict]:
    """One measurement of ``spec`` on one rank and on ``ranks`` ranks, the two workers
    taking turns on the machine: both build and warm up at once, then each pair of blocks
    (coupled, then DEM alone) of one worker runs while the other waits, in ``turn_order``.
    The two blocks of a turn k of the serial and the parallel worker lie seconds apart, not
    minutes as two runs one after the other would (this virtual machine's speed wanders by
    10-20 % over seconds to minutes: README, Speed), so the speed-up of each pair of turns
    compares like with like. Returns the serial and the parallel worker's figures."""
    blocks = int(spec["blocks"])
    deadline = wallclock.monotonic() + timeout
    with tempfile.TemporaryDirectory(prefix="bedload-bench-turns-") as turns:
        turns = Path(turns)
        workers = {}
        try:
            for role, n in zip(ROLES, (1, ranks)):
                cmd, env = _worker_command(dict(spec, turns=str(turns), role=role), n)
                with open(turns / f"{role}.stdout", "w") as out, open(turns / f"{role}.stderr", "w") as err:
                    workers[role] = (subprocess.Popen(cmd, env=env, stdout=out, stderr=err, cwd=ROOT), n)

            def collect(role: str) -> dict:
                proc, n = workers[role]
                proc.wait(timeout=max(deadline - wallclock.monotonic(), 1.0))
                return _worker_result(spec, n, proc.returncode, (turns / f"{role}.stdout").read_text(),
                                      (turns / f"{role}.stderr").read_text())

            def await_file(role: str, name: str) -> None:
                proc = workers[role][0]
                while not (turns / name).exists():
                    if proc.poll() is not None:
                        collect(role)  # raises with the worker's last words
                        raise RuntimeError(f"benchmark worker {role} ended before {name}")
                    if wallclock.monotonic() > deadline:
                        raise RuntimeError(f"benchmark workers {spec} took more than {timeout:.0f} s")
                    wallclock.sleep(Gate.POLL_S)

            for role in ROLES:
                await_file(role, f"{role}.ready")
            for k, role in turn_order(blocks):
                _signal(turns / f"{role}.go.{k}")
                await_file(role, f"{role}.done.{k}")
            return collect("serial"), collect("parallel")
        finally:
            for proc, _ in workers.values():
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()


def pair_speedups(serial: dict, parallel: dict, walls: str = "coupled_block_walls_s") -> list[float]:
    """The speed-up of each pair of turns: grain-steps per second of the parallel worker's
    block over those of the serial worker's block of the same turn (``walls``: the coupled
    or the DEM-alone blocks)."""
    return [(parallel["block_grain_steps"] / p) / (serial["block_grain_steps"] / s)
            for s, p in zip(serial[walls], parallel[walls])]


def median_interval(values: list[float], level: float = 0.95) -> list[float] | None:
    """Distribution-free confidence interval of the median of ``values`` (taken as
    independent draws): the order statistics x_(j) and x_(n+1-j), j the largest with
    P(B <= j - 1) <= (1 - level) / 2 for B ~ Binomial(n, 1/2), whose coverage is
    1 - 2 P(B <= j - 1) >= level (Conover, Practical Nonparametric Statistics, 3rd ed.,
    section 3.2). None when n is too small for any (level 0.95: n < 6)."""
    from scipy.stats import binom

    x, n = sorted(values), len(values)
    j = 0
    while j < n // 2 and binom.cdf(j, n, 0.5) <= (1.0 - level) / 2.0:
        j += 1
    return [x[j - 1], x[n - j]] if j else None


# -- the benchmark --------------------------------------------------------------------------
def point_time(plan: dict, grains: int) -> float:
    """Simulated time of a scaling or erodible point of ``grains`` grains [s]: the plan's
    ``scaling_time``, times ``equal_work_grains / grains`` when that is more than 1."""
    reference = plan["equal_work_grains"]
    return plan["scaling_time"] * max(1.0, reference / grains) if reference else plan["scaling_time"]


def machine_state() -> dict:
    return {"nproc": os.cpu_count(), "load_average": [round(x, 2) for x in os.getloadavg()],
            "python": sys.version.split()[0]}


def median_run(runs: list[dict], key: str = "coupled_over_dem") -> dict:
    """The run of ``runs`` whose ``key`` is the median (the lower of the two middle ones for
    an even count), with ``key + "_repeats"``: the figure of every run, in the order run.
    A run's figures stay together (its time split is that of its own ratio)."""
    values = [r[key] for r in runs]
    chosen = dict(sorted(runs, key=lambda r: r[key])[(len(runs) - 1) // 2])
    chosen[key + "_repeats"] = values
    return chosen


def run_bench(case_name: str = "default", quick: bool = False, ranks: int = 2, repeat: int = 1) -> dict:
    """Run the benchmark; returns its figures as one JSON-ready dict.

    ``quick`` is a tiny configuration (a few seconds) that exercises every part. ``repeat``
    runs every point that many times, each in a process of its own, the points taken in turn
    (all of them once, then all again: a change of the machine's speed falls on every
    point alike); each point reports the run of median coupled/DEM (``median_run``) and the
    figure of every run beside it (``coupled_over_dem_repeats``); the 2-rank point runs in
    turns once per round (``run_worker_pair``, ``ranks_figures``).
    """
    if repeat < 1:
        raise ValueError(f"repeat = {repeat!r} is not allowed: must be >= 1")
    plan = QUICK if quick else FULL
    t0 = wallclock.monotonic()
    machine = machine_state()
    # (a) + (b) on the case itself
    if quick:
        main_spec = {"kind": "quick", "sim_time": plan["default_time"], "blocks": plan["blocks"]}
    else:
        main_spec = {"kind": "builtin", "case": case_name, "sim_time": plan["default_time"],
                     "blocks": plan["blocks"]}
    specs = {"main": (main_spec, 1)}
    scaling_keys = []
    for n in (QUICK_SCALING_GRAINS if quick else SCALING_GRAINS):
        scaling_keys.append(f"scaling-{n}")
        specs[scaling_keys[-1]] = ({"kind": "erodible", "grains": n, "settle_time": plan["settle_time"],
                                    "sim_time": point_time(plan, n), "blocks": plan["blocks"]}, 1)
    n = QUICK_TWO_WAY_ERODIBLE_GRAINS if quick else TWO_WAY_ERODIBLE_GRAINS
    specs["two_way_erodible"] = ({"kind": "two_way_erodible", "grains": n, "settle_time": plan["settle_time"],
                                  "sim_time": point_time(plan, n), "blocks": plan["blocks"]}, 1)
    n_ranks = QUICK_RANKS_GRAINS if quick else RANKS_GRAINS
    ranks_spec = {"kind": "erodible", "grains": n_ranks, "settle_time": plan["settle_time"],
                  "sim_time": plan["ranks_time"], "blocks": plan["ranks_blocks"]}
    runs: dict[str, list[dict]] = {key: [] for key in specs}
    rounds: list[tuple[dict, dict]] = []  # the 2-rank point: (serial, parallel) of each round
    for round_ in range(repeat):
        for key, (spec, n_proc) in specs.items():
            log.info("bench: round %d of %d, %s on %d rank(s)", round_ + 1, repeat, spec, n_proc)
            runs[key].append(run_worker(spec, ranks=n_proc))
        log.info("bench: round %d of %d, %s on 1 and %d ranks in turns", round_ + 1, repeat, ranks_spec, ranks)
        if ranks > 1:
            rounds.append(run_worker_pair(ranks_spec, ranks))
        else:  # one rank: its own speed-up, 1
            serial = run_worker(ranks_spec, ranks=1)
            rounds.append((serial, serial))
    main = median_run(runs["main"])
    scaling = []
    for key in scaling_keys:
        r = median_run(runs[key])
        scaling.append({k: r[k] for k in POINT_KEYS + ("coupled_over_dem_repeats",)})
    r = median_run(runs["two_way_erodible"])
    two_way_erodible = {"case": r["case"], "drag_law": "di_felice", "flow": "kepsilon",
                        **{k: r[k] for k in POINT_KEYS + ("coupled_over_dem_repeats",)}}
    ranks_result = ranks_figures(rounds, ranks)
    costs = [p["coupled_us_per_grain_step"] for p in scaling]
    biggest = max(scaling, key=lambda p: p["grains"])
    at_10k = [p for p in scaling if p["grains"] >= 10_000]
    # S1 for 20 s measured: the default case is S1's flume condition; spin-up up to 5 s more
    s1_estimate = main["coupled_wall_per_sim_s"] * (20.0 + 5.0) if case_name == "default" and not quick else None
    machine["load_average_after"] = [round(x, 2) for x in os.getloadavg()]
    result = {
        "case": main["case"],
        "quick": quick,
        "kernels": main["kernels"],
        "grains": main["grains"],
        "mobile_grains": main["mobile_grains"],
        "dem_grain_steps_per_s": main["dem_grain_steps_per_s"],
        "coupled_grain_steps_per_s": main["coupled_grain_steps_per_s"],
        "coupled_over_dem": main["coupled_over_dem"],
        "coupled_over_dem_total": main["coupled_over_dem_total"],
        "block_ratios": main["block_ratios"],
        "coupled_over_dem_repeats": main["coupled_over_dem_repeats"],
        "repeat": repeat,
        "time_split": main["time_split"],
        "time_split_s": main["time_split_s"],
        "concurrent_s": main["concurrent_s"],
        "coupled_wall_per_sim_s": main["coupled_wall_per_sim_s"],
        "s1_20s_wall_estimate_s": s1_estimate,
        "scaling": scaling,
        "two_way_erodible": two_way_erodible,
        "coupled_over_dem_max": max([main["coupled_over_dem"], two_way_erodible["coupled_over_dem"]]
                                    + [p["coupled_over_dem"] for p in scaling]),
        "scaling_flatness": max(costs) / min(costs),
        "coupled_over_dem_at_10k": max(p["coupled_over_dem"] for p in at_10k) if at_10k else None,
        "ranks_speedup": ranks_result["coupled_speedup"],
        "ranks": ranks_result,
        "peak_memory_mib": biggest["peak_memory_mib"],
        "peak_memory_grains": biggest["grains"],
        "targets": TARGETS,
        "machine": machine,
        "bench_wall_s": round(wallclock.monotonic() - t0, 1),
    }
    return result


def ranks_figures(rounds: list[tuple[dict, dict]], ranks: int) -> dict:
    """The figures of the 2-rank point from each round's serial and parallel worker
    (``run_worker_pair``): the speed-up is the median over every pair of turns of every
    round, with its 95 % confidence interval (``median_interval``: the pairs taken as
    independent, which turns seconds apart on a drifting machine are not quite) and each
    round's median beside it; the rates are those of all the rounds' blocks together."""
    coupled = [pair_speedups(s, p) for s, p in rounds]
    dem = [pair_speedups(s, p, "dem_block_walls_s") for s, p in rounds]
    pooled, pooled_dem = [x for r in coupled for x in r], [x for r in dem for x in r]
    medians = [float(np.median(r)) for r in coupled]
    middle = median_run([{"speedup": m, "parallel": p} for m, (_, p) in zip(medians, rounds)], "speedup")["parallel"]

    def rate(side: int, walls: str) -> float:
        return (sum(r[side]["block_grain_steps"] * len(r[side][walls]) for r in rounds)
                / sum(sum(r[side][walls]) for r in rounds))

    return {
        "ranks": ranks, "grains": rounds[0][0]["grains"],
        "method": "turns",  # run_worker_pair: serial and parallel blocks in turn, A B B A
        "coupled_speedup": float(np.median(pooled)),
        "coupled_speedup_ci95": median_interval(pooled),
        "coupled_speedup_repeats": medians,
        "coupled_speedup_pairs": coupled,
        "dem_speedup": float(np.median(pooled_dem)),
        "dem_speedup_ci95": median_interval(pooled_dem),
        "dem_speedup_repeats": [float(np.median(r)) for r in dem],
        "dem_speedup_pairs": dem,
        "serial_coupled_grain_steps_per_s": rate(0, "coupled_block_walls_s"),
        "parallel_coupled_grain_steps_per_s": rate(1, "coupled_block_walls_s"),
        "serial_dem_grain_steps_per_s": rate(0, "dem_block_walls_s"),
        "parallel_dem_grain_steps_per_s": rate(1, "dem_block_walls_s"),
        "serial_coupled_over_dem": [s["coupled_over_dem"] for s, _ in rounds],
        "parallel_coupled_over_dem": middle["coupled_over_dem"],
        "parallel_coupled_over_dem_repeats": [p["coupled_over_dem"] for _, p in rounds],
        "parallel_time_split": middle["time_split"],
        "turn_spans": [{"serial": s["block_spans"], "parallel": p["block_spans"]} for s, p in rounds],
    }


def _repeats(point: dict, key: str = "coupled_over_dem") -> str:
    """The figure of every run of a repeated point, for ``format_bench`` ('' for one run)."""
    values = point.get(key + "_repeats") or []
    if len(values) < 2:
        return ""
    return "   (median of " + ", ".join(f"{v:.3f}" for v in values) + ")"


def format_bench(r: dict) -> str:
    """A plain-text table of the figures of ``run_bench``."""
    def pct(x):
        return f"{100 * x:5.1f} %"
    m = r["machine"]
    rounds = f", every point run {r['repeat']} times" if r.get("repeat", 1) > 1 else ""
    lines = [f"bedload bench{' (quick)' if r['quick'] else ''}: case {r['case']}, {r['grains']} grains "
             f"({r['mobile_grains']} mobile){rounds}",
             f"  machine: {m['nproc']} cores, load average {m['load_average']} before, "
             f"{m['load_average_after']} after",
             f"  DEM alone      {r['dem_grain_steps_per_s'] / 1e6:8.3f} M grain-steps/s",
             f"  coupled        {r['coupled_grain_steps_per_s'] / 1e6:8.3f} M grain-steps/s",
             f"  coupled / DEM  {r['coupled_over_dem']:8.3f}   (target <= {r['targets']['coupled_over_dem_default']})"
             + _repeats(r),
             "  coupled wall time: " + ", ".join(f"{k} {pct(v)}" for k, v in r["time_split"].items())]
    overlapped = r.get("concurrent_s") or {}
    if any(overlapped.values()):
        lines.append("  done by the worker thread while LIGGGHTS ran (no wall time): "
                     + ", ".join(f"{k} {v:.3f} s" for k, v in overlapped.items()))
    if r["s1_20s_wall_estimate_s"] is not None:
        lines.append(f"  S1, 20 s measured + 5 s spin-up: about {r['s1_20s_wall_estimate_s']:.0f} s wall "
                     f"(target <= {r['targets']['s1_20s_wall']:.0f} s)")
    lines.append("  scaling (erodible bed, collision model):")
    lines.append(f"    {'grains':>8}{'DEM us/gs':>11}{'coupled us/gs':>15}{'coupled/DEM':>13}{'memory MiB':>12}")
    for p in r["scaling"]:
        lines.append(f"    {p['grains']:>8d}{p['dem_us_per_grain_step']:>11.3f}{p['coupled_us_per_grain_step']:>15.3f}"
                     f"{p['coupled_over_dem']:>13.3f}{p['peak_memory_mib']:>12.0f}" + _repeats(p))
    lines.append(f"    cost per grain-step max/min {r['scaling_flatness']:.3f} "
                 f"(target <= {r['targets']['scaling_flatness']})")
    e = r["two_way_erodible"]
    lines.append(f"  two-way erodible bed (collision model, Di Felice drag, k-epsilon flow), {e['grains']} grains "
                 f"({e['mobile_grains']} mobile): DEM {e['dem_us_per_grain_step']:.3f} us/gs, coupled "
                 f"{e['coupled_us_per_grain_step']:.3f} us/gs, coupled/DEM {e['coupled_over_dem']:.3f}" + _repeats(e))
    lines.append(f"  coupled/DEM at every point at most {r['coupled_over_dem_max']:.3f} "
                 f"(target <= {r['targets']['coupled_over_dem_max']})")
    rk = r["ranks"]
    def ci(key: str) -> str:
        bounds = rk.get(key + "_ci95")
        return f" [95 %: {bounds[0]:.2f}-{bounds[1]:.2f}]" if bounds else ""
    lines.append(f"  {rk['ranks']} ranks over 1 on {rk['grains']} grains, in turns: coupled x{rk['coupled_speedup']:.2f}"
                 f"{ci('coupled_speedup')}, DEM alone x{rk['dem_speedup']:.2f}{ci('dem_speedup')} "
                 f"(target >= {r['targets']['ranks_speedup']})" + _repeats(rk, "coupled_speedup"))
    lines.append(f"  peak memory at {r['peak_memory_grains']} grains: {r['peak_memory_mib']:.0f} MiB")
    lines.append(f"  benchmark wall time {r['bench_wall_s']:.0f} s")
    return "\n".join(lines)


if __name__ == "__main__":
    if len(sys.argv) >= 3 and sys.argv[1] == "worker":
        sys.exit(worker_main(sys.argv[2:]))
    print("usage: python -m coupling.tools.bench worker SPEC_JSON  (the benchmark itself: bedload bench)", file=sys.stderr)
    sys.exit(2)
