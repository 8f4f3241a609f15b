"""The compiled loops of the exchange kernels against their numpy definitions
(``coupling.kernels.native``, ``coupling/kernels/_native.c``).

Each test runs a kernel twice in the same process on the same input, with the compiled
loops and with numpy's (``native.enabled`` switched), and bounds the difference:

- interpolation weights, projection entries, the projection and the gather use only +, -,
  *, /, min and max in numpy's order: the results must be equal to the bit;
- the log-law factor takes one log, whose C library and numpy versions may differ by an ulp:
  2 ulp of the product;
- the drag laws take log10, pow, exp and sqrt of sums whose order numpy's einsum chooses:
  each differs by a few ulp, which the exponents of the laws (Re_p^(0.82 - 0.05 w), 10^poly,
  alpha^(1 - chi), with w = log10 Re_p <= 5) carry into C_D Re_p multiplied by at most
  ~ln(10) |w| |d poly/dw| + ... < 50: 1e-13 relative bounds it; a formula or a range of the
  standard curve coded wrong differs by more than 1e-4;
- the particle statistics' loops (profile bins, hop tracker, bed collisions) sum as numpy
  does (pairwise, bincount's order) and leave the bins of collisions at a bin edge to numpy's
  atan2 and log10: every sum, histogram and tracker array must be equal to the bit.

Where a C compiler and the Python headers are present, the install must have built the
loops (``setup.py``): the test fails if they are missing there, and is skipped elsewhere.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from cfd import native as fluid_native
from cfd.grid import Grid
from cfd.state import AppliedExchange
from coupling.coupler.coupler import Coupler
from coupling.coupler.grains import GrainCount
from coupling.coupler.ranks import Ranks
from coupling.coupler.sources import ExchangeRecord
from coupling.engine.bed import BED_TYPE, MOBILE_TYPE
from coupling.engine.liggghts import Liggghts
from coupling.kernels import drag, exchange, native

BUILDABLE = bool(shutil.which((sysconfig.get_config_var("CC") or "cc").split()[0])) and \
    Path(sysconfig.get_paths()["include"], "Python.h").exists()

GRIDS = {
    "uniform": Grid(length_x=0.1, nx=1, depth=0.04, ny=32),
    "stretched": Grid(length_x=0.1, nx=1, depth=0.04, ny=40, stretching=1.05),
    "erodible": Grid(length_x=0.1, nx=1, depth=0.05, ny=24, y_bottom=-0.01),
}
NAMES = ["U", "V", "k", "eps", "nu_t", "dUdy"]


def compiled_module():
    try:
        from coupling.kernels import _native
    except ImportError as error:
        if BUILDABLE:
            pytest.fail(f"a C compiler and the Python headers are here, but the compiled kernels are not built "
                        f"({error}): reinstall (pip install -e .)")
        pytest.skip("no C compiler or Python headers: bedload runs its numpy kernels")
    return _native


@pytest.fixture
def both(monkeypatch):
    """``both(f)``: f() with the compiled loops, then with numpy's."""
    module = compiled_module()

    def run(f):
        monkeypatch.setattr(native, "_native", module)
        monkeypatch.setattr(native, "enabled", True)
        compiled = f()
        monkeypatch.setattr(native, "enabled", False)
        reference = f()
        return compiled, reference

    return run


def grains(grid: Grid, n: int = 400, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Grains all over the column and beyond it, some exactly at faces and centres."""
    rng = np.random.default_rng(seed)
    y = rng.uniform(grid.y_bottom - 0.01, grid.depth + 0.01, n)
    k = min(8, grid.ny)
    y[:k] = grid.y_faces[:k]
    y[10:10 + k] = grid.y_centres[:k]
    y[20] = grid.y_faces[-1]
    return rng.uniform(0.0, grid.length_x, n), y


@pytest.mark.parametrize("name", GRIDS)
def test_interpolation_equals_numpys(both, name):
    grid = GRIDS[name]
    x, y = grains(grid)
    stack = np.random.default_rng(4).normal(size=(len(NAMES), grid.ny))
    roughnesses = [None] if grid.y_bottom < 0 else [None, 0.001]
    for roughness in roughnesses:
        compiled, reference = both(lambda: exchange.interpolate_stack(grid, NAMES, stack, x, y,
                                                                       log_law_roughness=roughness))
        for key in NAMES:
            if roughness is not None and key == "U":
                np.testing.assert_array_max_ulp(compiled[key], reference[key], maxulp=2)
            else:
                assert np.array_equal(compiled[key], reference[key]), key


@pytest.mark.parametrize("name", GRIDS)
@pytest.mark.parametrize("diameter", [0.0005, 0.005, 0.02])
def test_projection_stencil_projection_and_gather_equal_numpys(both, name, diameter):
    grid = GRIDS[name]
    x, y = grains(grid)
    rng = np.random.default_rng(5)
    values = rng.normal(size=(x.size, 5))
    fields = rng.normal(size=(3, grid.ny))
    (c_index, c_weight, _), (r_index, r_weight, _) = both(lambda: exchange._projection_entries(grid, x, y, diameter))
    assert np.array_equal(c_index, r_index) and np.array_equal(c_weight, r_weight)
    stencil = exchange.projection_stencil(grid, x, y, diameter)
    compiled, reference = both(lambda: stencil.project(values))
    assert np.array_equal(compiled, reference)
    compiled, reference = both(lambda: stencil.gather(fields))
    assert np.array_equal(compiled, reference)


def test_projection_and_gather_of_a_two_dimensional_stencil_equal_numpys(both):
    """The projection and gather loops do not depend on nx (the 2-D stencil's entries are
    numpy's on both sides)."""
    grid = Grid(length_x=0.1, nx=8, depth=0.04, ny=8)
    x, y = grains(grid, n=100)
    stencil = exchange.projection_stencil(grid, x, y, 0.012)
    rng = np.random.default_rng(6)
    values, fields = rng.normal(size=(100, 3)), rng.normal(size=(2, 64))
    for f in (lambda: stencil.project(values), lambda: stencil.gather(fields)):
        compiled, reference = both(f)
        assert np.array_equal(compiled, reference)


@pytest.mark.parametrize("law", ["reference", "standard", "di_felice"])
@pytest.mark.parametrize("components", [2, 3])
def test_drag_coefficients_equal_numpys(both, law, components):
    """Relative speeds from 1e-9 to 20 m/s (Re_p from 0 to 1e5 for a 5 mm grain in water: every
    range of the standard curve) and voidages from 0.35 to 1."""
    rng = np.random.default_rng(7)
    n = 3000
    u_rel = rng.normal(size=(n, components)) * np.logspace(-9, 1.3, n)[:, None]
    u_rel[0] = 0.0
    voidage = rng.uniform(0.35, 1.0, n)
    compiled, reference = both(lambda: drag.drag_coefficient(u_rel, 0.005, 1000.0, 1.0e-6, law, voidage))
    assert np.all(np.isfinite(compiled))
    assert np.max(np.abs(compiled - reference) / reference) <= 1e-13


def test_drag_coefficient_refuses_a_bad_voidage_as_numpy_does(both):
    u_rel = np.ones((3, 3))
    for voidage in (np.array([0.5, 0.0, 1.0]), np.array([0.5, 1.2, 1.0])):
        with pytest.raises(ValueError, match="voidage must lie in"):
            both(lambda: drag.drag_coefficient(u_rel, 0.005, 1000.0, 1e-6, "di_felice", voidage))


def test_the_compiled_loops_are_in_use_where_they_can_be_built():
    """The coupled tests and runs of this environment use the compiled loops (unless told not to)."""
    compiled_module()
    if os.environ.get(native.ENVIRONMENT, "auto") in ("auto", "compiled"):
        assert native.enabled and native.kernels() == "compiled"
        assert fluid_native.available and fluid_native.enabled  # cfd._native, built beside it


@pytest.mark.parametrize("choice, expected", [("numpy", "numpy"), ("auto", None), ("NumPy ", "numpy")])
def test_the_environment_chooses_the_loops(choice, expected):
    env = {**os.environ, native.ENVIRONMENT: choice}
    result = subprocess.run([sys.executable, "-c", "from coupling.kernels import native; print(native.kernels())"],
                            env=env, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == (expected or ("compiled" if BUILDABLE else "numpy"))


@pytest.mark.parametrize("choice", ["fast", "compiled"])
def test_loops_that_cannot_be_had_are_one_line_and_exit_2(choice, tmp_path):
    """A value not allowed, or the compiled loops asked for where they are not (simulated by a
    directory ahead on the path whose ``coupling.kernels._native`` fails to import)."""
    env = {**os.environ, native.ENVIRONMENT: choice}
    if choice == "compiled":
        root = Path(__file__).resolve().parents[1]
        # an import hook that refuses the compiled module, as if it had not been built
        (tmp_path / "sitecustomize.py").write_text(
            "import sys\nclass Block:\n    def find_spec(self, name, path=None, target=None):\n"
            "        if name == 'coupling.kernels._native':\n            raise ImportError('not built here')\n"
            "sys.meta_path.insert(0, Block())\n")
        env["PYTHONPATH"] = os.pathsep.join([str(tmp_path), str(root), env.get("PYTHONPATH", "")])
    result = subprocess.run([sys.executable, "-m", "coupling", "cases"], env=env, capture_output=True, text=True)
    assert result.returncode == 2, (result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("bedload: error: BEDLOAD_KERNELS"), result.stderr
    if choice == "fast":
        assert "'fast' is not allowed: must be one of auto, numpy, compiled" in lines[0]
    else:
        assert "the compiled kernels are not built" in lines[0]


def test_a_coupled_interval_is_the_same_with_either_loops(tmp_path, monkeypatch):
    """The default case (two-way k-epsilon, sheltered grains, the standard drag law) for three
    intervals with each set of loops: the drag written to LIGGGHTS and the fluid velocity agree
    to 1e-12 relative (the drag coefficients' 1e-13 of above, through the fluid's linear
    solve and three intervals of the grains' own motion)."""
    module = compiled_module()
    from coupling.tools.common import resolve_case
    case = resolve_case(None).replace(run={"overlap": False})
    results = []
    for enabled in (True, False):
        monkeypatch.setattr(native, "_native", module)
        monkeypatch.setattr(native, "enabled", enabled)
        monkeypatch.setattr(fluid_native, "enabled", enabled)  # the 1DV fluid step's loop too
        with Liggghts(tmp_path / f"log.{enabled}") as lmp, Coupler(case, lmp) as coupler:
            coupler.add_grains(60)
            for _ in range(3):
                coupler.step()
            order = np.argsort(coupler.sample.ids)
            results.append((coupler.sample.ids[order], coupler.sample.drag[order], coupler.flow.state.U.copy()))
    (ids_c, drag_c, U_c), (ids_n, drag_n, U_n) = results
    assert np.array_equal(ids_c, ids_n)
    scale = np.max(np.abs(drag_n))
    assert scale > 0.0
    assert np.max(np.abs(drag_c - drag_n)) <= 1e-12 * scale
    assert np.max(np.abs(U_c - U_n)) <= 1e-12 * np.max(np.abs(U_n))


@pytest.mark.parametrize("redraw_every_step", [False, True])
@pytest.mark.parametrize("order", ["sorted", "shuffled"])
def test_eddy_fluctuations_equal_numpys(both, redraw_every_step, order):
    """Two eddy-dispersion streams of one seed, over 50 intervals in which eddies expire,
    grains come and go and larger ids arrive (the per-id arrays grow), in increasing id
    order or in LIGGGHTS' reordered one, with k = 0 and eps <= 0 or NaN at some grains: the
    same draws, fluctuations, lifetimes and seen flags to the bit (the loops are arithmetic
    and sqrt only)."""
    from coupling.config.settings import DispersionConfig
    from coupling.kernels.dispersion import EddyDispersion

    rng = np.random.default_rng(8)
    steps = []
    for i in range(50):
        top = 100 + 20 * i  # new, larger ids: the arrays grow during the run
        ids = rng.choice(np.arange(1, top), 60, replace=False).astype(np.int32)
        if order == "sorted":
            ids = np.sort(ids)
        k, eps = rng.uniform(0.0, 1e-2, 60), rng.uniform(1e-3, 1.0, 60)
        k[:3] = 0.0  # no turbulence: no correlation
        eps[3], eps[4], eps[5] = 0.0, -1.0, np.nan  # lifetime 0: redrawn at the next interval
        steps.append((ids, k, eps, rng.uniform(0.0, 1e-4, 60), rng.uniform(-5.0, 50.0, 60)))

    def run():
        dispersion = EddyDispersion(5, DispersionConfig(redraw_every_step=redraw_every_step))
        out = [np.concatenate(dispersion.sample(*step, 1e-3)) for step in steps]
        return np.array(out), dispersion.state_dict()

    (compiled, state_c), (reference, state_n) = both(run)
    assert np.array_equal(compiled, reference)
    assert state_c.keys() == state_n.keys()
    for key in state_c:
        if isinstance(state_c[key], np.ndarray):
            assert np.array_equal(state_c[key], state_n[key]), key
        else:
            assert state_c[key] == state_n[key], key


@pytest.mark.parametrize("ids, message", [([3, 0, 5], "atom ids must be positive"),
                                          ([3, 7, 3], "ids must be unique")])
def test_eddy_fluctuations_refuse_bad_ids_as_numpy_does(both, ids, message):
    """An id below 1, or one expiring twice, is refused by either loop, with the same message
    and nothing drawn."""
    from coupling.config.settings import DispersionConfig
    from coupling.kernels.dispersion import EddyDispersion

    def run():
        dispersion = EddyDispersion(5, DispersionConfig())
        with pytest.raises(ValueError, match=message):
            dispersion.sample(np.array(ids), np.full(3, 1e-3), np.full(3, 1e-2), np.zeros(3), np.zeros(3), 1e-3)
        return dispersion.state_dict()["bit_generator"]

    compiled, reference = both(run)
    assert compiled == reference


def test_non_drag_force_estimates_equal_numpys(both):
    """``NonDragForces.estimate`` over 20 intervals of grains that come and go, some free of
    contacts (the engine's force their drag plus their weight, to round-off) and some not, with
    and without the engine's force: the same forces and the same stored state, to the bit."""
    from coupling.coupler.grains import NonDragForces

    rng = np.random.default_rng(9)
    gravity = np.array([0.29, -9.8, 0.0])
    steps = []
    for interval in range(20):
        ids = np.sort(rng.choice(np.arange(1, 300), 120, replace=False)).astype(np.int32)
        mass = rng.uniform(1e-4, 2e-4, 120)
        velocity, drag = rng.normal(size=(120, 3)), rng.normal(size=(120, 3)) * 1e-3
        force = drag + mass[:, None] * gravity
        force[::3] += rng.normal(size=(40, 3)) * 1e-3  # a contact acts on every third grain
        steps.append((ids, velocity, mass, drag, interval, 1e-3, None if interval % 5 == 0 else force))

    def run():
        estimate = NonDragForces(gravity)
        out = np.array([estimate.estimate(*step) for step in steps])
        return out, estimate.velocity.copy(), estimate.seen.copy()

    (compiled, v_c, seen_c), (reference, v_n, seen_n) = both(run)
    assert np.array_equal(compiled, reference)
    assert np.array_equal(v_c, v_n) and np.array_equal(seen_c, seen_n)


def test_the_compiled_loops_refuse_what_they_do_not_know():
    """An unknown drag law code is a ValueError (not a read of a missing voidage), and a gather
    of no fields gives no rows, as numpy's does."""
    module = compiled_module()
    with pytest.raises(ValueError, match="unknown law code 3"):
        module.drag_coefficient(np.ones((2, 3)), 3, 3, 1.0, 0.005, 0.4, 1e-6, None, np.empty(2))
    grid = GRIDS["uniform"]
    stencil = exchange.projection_stencil(grid, np.array([0.01, 0.02]), np.array([0.01, 0.02]), 0.005)
    out = np.empty((0, 2))
    module.gather(np.ascontiguousarray(stencil.index, dtype=np.intp), np.ascontiguousarray(stencil.weight),
                  np.zeros((0, grid.ny)), out, 2, 0)  # the compiled loop whatever BEDLOAD_KERNELS says
    assert out.shape == (0, 2)


def test_the_doctor_reports_loops_that_cannot_be_had_instead_of_refusing():
    env = {**os.environ, native.ENVIRONMENT: "fast"}
    result = subprocess.run([sys.executable, "-m", "coupling", "doctor"], env=env, capture_output=True, text=True,
                            timeout=120)
    line = [ln for ln in result.stdout.splitlines() if ln.startswith("kernels")]
    assert line and "BEDLOAD_KERNELS = 'fast' is not allowed" in line[0], result.stdout + result.stderr


# -- the particle statistics (coupling.driver.statistics) ---------------------------------------

STATS_LENGTH_X = 0.05  # [m]
STOKES_PER_SPEED = 1444.4  # [s/m]


def particle_statistics():
    """Statistics of a 5 cm bed, 4 cm deep (bins from -2.5 mm), collisions below 4 mm."""
    from coupling.driver.statistics import ParticleStatistics

    return ParticleStatistics(depth=0.04, y_low=-0.0025, bin_width=0.00125, area=0.006, grain_volume=6.5e-8,
                              near_bed=0.004, length_x=STATS_LENGTH_X, stokes_per_speed=STOKES_PER_SPEED,
                              moving_speed=0.01)


def statistics_samples(count: int = 50, pool: int = 80, seed: int = 10) -> list[tuple]:
    """``count`` samples (ids as LIGGGHTS gives them, int32, in no order; x, y, u, v) of grains
    hopping over the bed at -0.3 to 1 m/s (x wraps across the 5 cm period every 10 samples or
    so, both ways), some below and some above the profile bins; each grain is missing from 15 %
    of the samples (so it comes back after gaps), a block of them from samples 10-13, every
    grain from sample 25. Six more grains, each in two samples, hit the bed with angles or log10
    St at bin edges (samples 31, 35 and 41: the bins left to numpy), at 90 degrees, at St below
    and above the histogram, and rising (a hop of negative height)."""
    from coupling.driver.statistics import STOKES_BINS

    rng = np.random.default_rng(seed)
    dt = 0.005  # [s]
    period = rng.integers(4, 12, pool)  # samples per hop
    phase, height = rng.uniform(0.0, 1.0, pool), rng.uniform(0.0005, 0.006, pool)
    base = np.full(pool, 0.0005)
    base[:5], base[5:10] = -0.004, 0.05  # below the bins (near the bed) and above them (far from it)
    speed, x0 = rng.uniform(-0.3, 1.0, pool), rng.uniform(0.0, STATS_LENGTH_X, pool)
    present = rng.uniform(size=(count, pool)) < 0.85
    present[10:14, 20:30] = False
    present[25] = False
    special = {  # sample: (id, u, v, y) of the crafted grains
        30: (201, 1.0, -np.tan(np.radians(20.0)), 0.002), 31: (201, 1.0, 0.5, 0.001),
        34: (202, 0.5, -0.2, 0.002), 35: (202, -1.0, np.tan(np.radians(36.0)), 0.001),
        40: (203, 0.3, -10.0 ** STOKES_BINS[120] / STOKES_PER_SPEED, 0.002), 41: (203, 0.3, 0.1, 0.001),
        15: (204, 0.0, -0.1, 0.002), 16: (204, 0.0, 0.1, 0.001),
        18: (205, 0.2, -1e-8, 0.002), 19: (205, 0.2, 0.1, 0.001),
        20: (205, 0.2, -200.0, 0.002), 21: (205, 0.2, 0.1, 0.001),
        44: (206, 0.2, -0.1, 0.001), 45: (206, 0.2, 0.1, 0.002),
    }
    out = []
    for k in range(count):
        g = np.flatnonzero(present[k])
        rng.shuffle(g)
        s = (k / period[g] + phase[g]) % 1.0  # fraction of the hop flown
        y = base[g] + height[g] * np.sin(np.pi * s)
        v = height[g] * np.pi / (period[g] * dt) * np.cos(np.pi * s)
        u = speed[g] + 0.05 * rng.normal(size=g.size)
        x = (x0[g] + speed[g] * k * dt) % STATS_LENGTH_X
        ids = g + 1
        if k in special:
            grain, u_s, v_s, y_s = special[k]
            ids, x = np.append(ids, grain), np.append(x, 0.01 * (grain - 200))
            u, v, y = np.append(u, u_s), np.append(v, v_s), np.append(y, y_s)
        out.append((ids.astype(np.int32), x, y, u, v))
    return out


class OtherRank:
    """A communicator of two ranks (``Get_size``, ``allgather``) in which the other rank hands
    over, for every id, the row of a grain it saw in the previous sample, descending at 0.2 m/s
    (``hand_over``: the grains that arrive here adopt it)."""

    def __init__(self):
        self.calls = 0

    def Get_size(self):
        return 2

    def allgather(self, outgoing):
        self.calls += 1  # one hand-over per record, after samples has counted it
        ids = np.arange(400)
        rows = [np.full(400, -0.2), np.full(400, 0.3), np.full(400, 0.003), np.ones(400, dtype=bool),
                np.full(400, self.calls - 1, dtype=np.int64), (0.001 * ids) % STATS_LENGTH_X, np.full(400, 0.02)]
        return [outgoing, [ids] + rows]


def assert_same_bits(a, b, where="state"):
    """a and b the same to the bit (arrays: dtype, shape and bytes; floats: bytes; NaN payloads
    and the sign of zeros included), recursively through dicts."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            assert_same_bits(a[key], b[key], f"{where}/{key}")
    elif isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        assert (a.dtype, a.shape) == (b.dtype, b.shape) and a.tobytes() == b.tobytes(), where
    elif isinstance(a, float):
        assert type(b) is float and np.float64(a).tobytes() == np.float64(b).tobytes(), (where, a, b)
    else:
        assert type(a) is type(b) and a == b, (where, a, b)


@pytest.mark.parametrize("mpi", [False, True], ids=["serial", "handed-over"])
def test_particle_statistics_equal_numpys(both, monkeypatch, mpi):
    """``ParticleStatistics.record`` over the 50 samples of ``statistics_samples``: every sum,
    histogram, series, scalar and tracker array the same to the bit with the compiled loops
    (``native.profiles``, ``native.collisions``) as with numpy's. The collisions' angles and
    log10 St are the C library's atan2 and log10, which may differ from numpy's by an ulp: equal
    bins, and the three samples whose values lie at bin edges are binned by numpy
    (``_bin_hits``, called there only). "handed-over": under a communicator of two ranks, the
    grains that arrive take the other rank's rows (``hand_over``) before the loop."""
    from coupling.driver.statistics import ParticleStatistics

    samples = statistics_samples()
    concentration = np.linspace(0.0, 0.01, 30)
    binned = []
    bin_hits = ParticleStatistics._bin_hits

    def counted(self, *hits):
        binned[-1] += 1
        return bin_hits(self, *hits)

    monkeypatch.setattr(ParticleStatistics, "_bin_hits", counted)

    def run():
        binned.append(0)
        stats, comm = particle_statistics(), OtherRank() if mpi else None
        hops, impacts = [], []
        for k, (ids, x, y, u, v) in enumerate(samples):
            stats.record(ids, x, y, u, v, q_s=1e-4 * k, concentration_profile=concentration * k, comm=comm)
            hops.append(list(stats._hops_now))
            impacts.append(stats.n_impacts)
        return stats, hops, impacts

    (compiled, hops_c, _), (reference, hops_n, impacts) = both(run)
    assert_same_bits(compiled.state_dict(), reference.state_dict())
    assert_same_bits({"hops": np.array(hops_c)}, {"hops": np.array(hops_n)})
    # the samples do what the docstring says
    assert binned == [3, np.count_nonzero(np.diff(impacts, prepend=0))]
    r = reference.reduced(None)
    assert r["n_impacts"] > 200 and 0 < r["n_hops"] < r["n_impacts"] and 0 < r["n_hop_lengths"] <= r["n_impacts"]
    assert mpi or r["n_hop_lengths"] < r["n_hops"]
    assert reference.count.sum() < reference.sum_grains and np.all(reference.stokes_hist[[0, -1]] > 0)
    assert reference.impact_hist[-1] > 0 and np.isnan(reference.tracker.path_x).any()


@pytest.mark.parametrize("n", [1, 7, 8, 9, 16, 17, 127, 128, 129, 136, 255, 257, 1000, 4099, 20000])
def test_statistics_sums_equal_numpys_at_every_size(both, n):
    """Four samples of n grains near the bed, descending and rising in turn (2n collisions, hops
    of either sign, n hop lengths known): numpy sums the moving grains' u, the hop heights and the hop lengths pairwise
    (in blocks of 8 up to 128 values, halves beyond), the compiled loop likewise: the same bits."""
    rng = np.random.default_rng(n)
    ids = rng.permutation(np.arange(1, 3 * n + 1))[:n]
    x = rng.uniform(0.0, STATS_LENGTH_X, (4, n))
    y = rng.uniform(-0.003, 0.004, (4, n))
    u = rng.normal(size=(4, n)) * 10.0 ** rng.uniform(-3.0, 1.0, (4, n))
    down_up = np.array([[-1.0], [1.0], [-1.0], [1.0]])
    v = np.abs(rng.normal(size=(4, n))) * 10.0 ** rng.uniform(-3.0, 1.0, (4, n)) * down_up

    def run():
        stats = particle_statistics()
        for k in range(4):
            stats.record(ids, x[k], y[k], u[k], v[k], q_s=0.0)
        return stats

    compiled, reference = both(run)
    assert_same_bits(compiled.state_dict(), reference.state_dict())
    assert reference.n_impacts == 2 * n and reference.n_hops > 0 and reference.series["hop_length_count"][-1] == n


def test_compiled_collisions_refuse_duplicate_ids_and_other_dtypes(monkeypatch):
    """A sample naming a grain twice is a ValueError that leaves the tracker as it was (numpy's
    fancy assignment would keep one of the rows); tracker arrays of another dtype a TypeError."""
    monkeypatch.setattr(native, "_native", compiled_module())
    monkeypatch.setattr(native, "enabled", True)
    stats = particle_statistics()
    stats.record(np.array([1, 2, 3]), np.full(3, 0.01), np.full(3, 0.002), np.ones(3), -np.ones(3), q_s=0.0)
    before = stats.state_dict()["tracker"]
    with pytest.raises(ValueError, match="an id appears twice"):
        stats.record(np.array([3, 2, 4, 2]), np.full(4, 0.01), np.full(4, 0.001), np.ones(4), np.ones(4), q_s=0.0)
    assert_same_bits(stats.state_dict()["tracker"], before)
    stats.tracker.seen = stats.tracker.seen.astype(np.int8)
    with pytest.raises(TypeError, match="seen must be contiguous bool"):
        stats.record(np.array([1]), np.full(1, 0.01), np.full(1, 0.001), np.ones(1), np.ones(1), q_s=0.0)


def test_particle_statistics_of_coupled_intervals_equal_numpys(tmp_path, monkeypatch):
    """The samples of 40 intervals of the default case (60 grains dropped onto the bed, falling
    and bouncing), each recorded by two statistics of the run (``run.particle_statistics``), one
    with the compiled loops and one with numpy's: the same state to the bit."""
    module = compiled_module()
    from coupling.driver.run import particle_statistics as run_statistics
    from coupling.tools.common import resolve_case
    case = resolve_case(None).replace(run={"overlap": False})
    coupler_loops = native.enabled  # the coupler's own kernels run as chosen
    monkeypatch.setattr(native, "_native", module)
    with Liggghts(tmp_path / "log") as lmp, Coupler(case, lmp) as coupler:
        coupler.add_grains(60)
        stats = {True: run_statistics(case, coupler), False: run_statistics(case, coupler)}
        for _ in range(40):
            coupler.step()
            s = coupler.sample
            for enabled, st in stats.items():
                monkeypatch.setattr(native, "enabled", enabled)
                st.record(s.ids, s.x, s.y, s.u, s.v, st.transport_rate(s.u),
                          concentration_profile=coupler.concentration.mean(axis=1))
            monkeypatch.setattr(native, "enabled", coupler_loops)
    assert_same_bits(stats[True].state_dict(), stats[False].state_dict())
    assert stats[False].count.sum() > 0 and stats[False].n_impacts > 0  # 11 here


# -- the coupler's per-cell loops: the momentum budget and the fluid fields ---------------------------
class _Column:
    """A fluid for the budget: a state with U (ny, nx) and a made-up wall function u* = 0.05 U_1
    (the budget only needs some u*(U_1))."""

    def __init__(self, U):
        self.state = type("State", (), {"U": U})()

    def wall_shear_velocity(self, U1):
        return 0.05 * U1


@pytest.mark.parametrize("ny, nx", [(4, 1), (5, 1), (32, 1), (40, 2), (9, 3), (7, 9), (200, 1), (4, 130)])
@pytest.mark.parametrize("two_way", [True, False])
def test_column_budget_sums_equal_numpys(both, ny, nx, two_way):
    """``ColumnBudget.accumulate`` over 12 steps of random columns (sums of more than 8 and
    more than 128 values along y and along x: numpy's pairwise sums), with the wall drag
    coefficient of the step given or computed, signed zeros in U and C = 1 (alpha = 0), a
    NaN force in one step and a NaN velocity in another (numpy carries it): every sum of the
    window the same to the bit."""
    from cfd.state import AppliedExchange
    from coupling.coupler.budget import ColumnBudget

    grid = Grid(length_x=0.1, nx=nx, depth=0.04, ny=ny, stretching=1.07)
    rng = np.random.default_rng(ny * 1000 + nx)
    U = [rng.uniform(-0.5, 1.0, size=(ny, nx)) for _ in range(13)]
    U[3][0, 0], U[4][0, 0] = -0.0, 0.0  # the sign of a zero velocity
    U[9][-1, -1] = np.nan
    f_x = [rng.normal(size=(ny, nx)) * 10.0 ** rng.integers(-6, 6) for _ in range(12)]
    f_x[6][0, -1] = np.nan
    C = [rng.uniform(0.0, 0.6, size=(ny, nx)) for _ in range(12)]
    C[2][:] = 1.0
    zero = np.zeros((ny, nx))

    def run():
        flow = _Column(U[0])
        budget = ColumnBudget(grid, flow, 0.29)
        sums = []
        for n in range(12):
            old = flow.state
            flow.state = type("State", (), {"U": U[n + 1]})()
            applied = AppliedExchange(force_x=f_x[n], force_y=zero, U_drag=zero, V_drag=zero, dt=1e-3) \
                if two_way else None
            # the coefficient as the fluid step took it, given every other step
            wall_drag = (old, 0.0025 * np.abs(old.U[0])) if n % 2 else None
            budget.accumulate(applied, C[n], 1000.0, 1e-3 * n, wall_drag)
            sums.append([budget.window[key] for key in ("n", "start", "body", "wall", "particles")])
            if n == 7:
                budget.reset(1e-3 * n)
        return np.array(sums, dtype=float)

    compiled, reference = both(run)
    assert np.array_equal(compiled.view(np.uint64), reference.view(np.uint64))
    # the NaN velocity is the new one of step 8, after the reset of step 7: its window carries it
    assert np.isnan(reference[8:, 1]).all() and not np.isnan(reference[:8, 1]).any()
    if two_way:  # the NaN force of step 6 until the reset
        assert np.isnan(reference[6:8, 4]).all() and not np.isnan(reference[8:, 4]).any()


@pytest.mark.parametrize("ny, nx, stretching, bed", [(24, 1, 1.0, "rough_wall"), (24, 1, 1.08, "rough_wall"),
                                                     (4, 1, 1.0, "rough_wall"), (5, 1, 1.2, "no_slip"),
                                                     (24, 3, 1.1, "rough_wall"), (16, 2, 1.05, "no_slip")])
def test_fluid_fields_equal_numpys(both, ny, nx, stretching, bed):
    """``FluidFieldCache.get`` on uniform and stretched grids down to four cells, one and
    several columns, rough wall (the wall function's dU/dy at the first centre) and no-slip
    bottom, with a zero first-cell velocity and a signed zero (a state holds no NaN): the
    seven fields the same to the bit."""
    from cfd.config import FlowConfig
    from cfd.solver import FlowModel
    from cfd.state import FlowState

    from coupling.coupler.fields import FluidFieldCache

    y_bottom = 0.0 if bed == "rough_wall" else -0.01
    grid = Grid(length_x=0.1, nx=nx, depth=0.04, ny=ny, stretching=stretching, y_bottom=y_bottom)
    config = FlowConfig(slope=0.01, depth=0.04, bed=bed)
    flow = FlowModel(grid, config)
    rng = np.random.default_rng(ny + nx)
    U = rng.uniform(-0.1, 0.6, size=(ny, nx))
    U[0, 0] = 0.0
    U[-1, 0] = -0.0
    V = rng.normal(size=(ny + 1, nx)) * 1e-3
    flow.set_state(FlowState(U=U, V=V, k=rng.uniform(1e-5, 1e-3, size=(ny, nx)),
                             eps=rng.uniform(1e-5, 1e-2, size=(ny, nx)), P=np.zeros((ny, nx))))
    C = rng.uniform(0.0, 0.5, size=(ny, nx))

    def run():
        fields, names, stack = FluidFieldCache(grid, flow, config.constants.kappa, bed == "rough_wall").get(C)
        assert not stack.flags.writeable and all(fields[n].base is stack for n in names)
        return stack.copy()

    compiled, reference = both(run)
    assert np.array_equal(compiled.view(np.uint64), reference.view(np.uint64))


def test_the_fluid_fields_loop_refuses_a_wrong_stack():
    """The compiled fluid fields write into a stack of 7 x ny x nx float64 only."""
    module = compiled_module()
    from coupling.coupler.fields import CentreGradient

    gradient = CentreGradient(np.arange(4.0))
    cells = np.zeros((4, 1))
    with pytest.raises(TypeError, match="out must be contiguous float64"):
        native.fluid_fields(cells, np.zeros((5, 1)), cells, cells, cells, cells, gradient, None, 1.0,
                            np.empty((7, 4), dtype=np.float32))
    with pytest.raises(ValueError, match="out: 192 bytes, expected 224"):
        module.fluid_fields(cells, np.zeros((5, 1)), cells, cells, cells, cells, np.empty((6, 4)), 1,
                            np.empty(0), np.empty(0), np.empty(0), 2.0, 1.0, 1.0, None, 1.0)


def drag_terms_inputs(n: int, seed: int = 11) -> dict:
    """The inputs of ``grains.drag_terms`` for n grains around a roughness layer (crest 5 mm above a
    trough at 0): grains below the trough, on it (s = 0, and s = -0.0 from y = -0.0), inside, on
    and above the crest; some at rest (the signs of zero), some with C beyond the law's clip."""
    rng = np.random.default_rng(seed)
    y = rng.uniform(-0.004, 0.012, n)
    velocity = rng.normal(size=(n, 3)) * 0.3
    u_f, v_f = rng.normal(size=n) * 0.05, rng.normal(size=n) * 0.03
    concentration = rng.uniform(-0.05, 0.7, n)
    special = [(0.0, 0.0), (-0.0, 0.0), (0.005, 0.3), (0.0025, 0.64), (-0.001, 0.0)]
    for p, (height, c) in enumerate(special[:n]):
        y[p], concentration[p] = height, c
        velocity[p] = 0.0
        u_f[p] = v_f[p] = 0.0
    return {"velocity": velocity, "u_f": u_f, "v_f": v_f, "mean_u": rng.uniform(0.0, 0.8, n),
            "mean_v": rng.normal(size=n) * 0.01, "concentration": concentration, "y": y,
            "mass": rng.uniform(1e-4, 2e-4, n), "other": rng.normal(size=(n, 3)) * 1e-3,
            "lift": rng.normal(size=n) * 1e-5}


def call_drag_terms(function, inputs: dict, law: str, drag_scale: float, sheltered: bool, implicit: bool):
    """``function`` (``grains.drag_terms`` or its numpy body) of ``inputs`` for a 5 mm grain in water."""
    from coupling.kernels.drag import DragLaw
    i = {key: value.copy() for key, value in inputs.items()}  # nothing the call changes carries over
    sheltering = (i["y"], 0.005, 0.0) if sheltered else None
    implicit = (i["mass"], i["other"], i["lift"], 1e-3) if implicit else None
    return function(i["velocity"], i["u_f"], i["v_f"], i["mean_u"], i["mean_v"], i["concentration"], 0.005, 1000.0,
                    1.0e-6, DragLaw.coerce(law), drag_scale, sheltering, implicit)


@pytest.mark.parametrize("law", ["reference", "standard", "di_felice"])
@pytest.mark.parametrize("sheltered", [False, True], ids=["open", "sheltered"])
@pytest.mark.parametrize("implicit", [False, True], ids=["explicit", "implicit"])
@pytest.mark.parametrize("drag_scale", [1.0, 1.37])
@pytest.mark.parametrize("n", [0, 1, 5, 300])
def test_the_compiled_drag_terms_are_numpys_to_the_bit(monkeypatch, law, sheltered, implicit, drag_scale, n):
    """``grains.drag_terms`` compiled (one loop) against its numpy body with the same (compiled)
    drag coefficients: every array to the bit, the signs of zeros included, over every branch of
    ``Coupler._drag`` (sheltering or not, each law, the terminal-velocity factor, the implicit
    drag, no grain)."""
    from coupling.coupler import grains
    monkeypatch.setattr(native, "_native", compiled_module())
    monkeypatch.setattr(native, "enabled", True)
    inputs = drag_terms_inputs(n)
    compiled = call_drag_terms(grains.drag_terms, inputs, law, drag_scale, sheltered, implicit)
    reference = call_drag_terms(grains._drag_terms, inputs, law, drag_scale, sheltered, implicit)
    names = ("coefficient", "target", "u_mean_rel", "fluctuation", "voidage", "shelter", "explicit")
    for name, c, r in zip(names, compiled, reference):
        if r is None:
            assert c is None and law != "di_felice", name
        else:
            assert_same_bits(c, r, name)
    if n == 300:  # the inputs reach what they are there for
        shelter = reference[5]
        assert not sheltered or (np.any(shelter == 0.0) and np.any((shelter > 0.0) & (shelter < 1.0))
                                 and np.any(shelter == 1.0) and np.signbit(shelter[1]))
        assert law != "di_felice" or np.any(reference[4] == 1.0 - 0.64) and np.any(reference[4] == 1.0)


@pytest.mark.parametrize("law", ["reference", "standard", "di_felice"])
def test_drag_terms_of_either_loops_agree(both, law):
    """With numpy's drag coefficients instead (BEDLOAD_KERNELS=numpy): the same arrays but for the
    coefficients and the explicit drag, 1e-13 relative (the drag laws' bound above)."""
    from coupling.coupler import grains
    inputs = drag_terms_inputs(300)
    compiled, reference = both(lambda: call_drag_terms(grains.drag_terms, inputs, law, 1.37, True, True))
    for k in (1, 2, 3, 4, 5):  # target, u_mean_rel, fluctuation, voidage, shelter
        if reference[k] is not None:
            assert_same_bits(compiled[k], reference[k], k)
    for k in (0, 6):  # coefficient, explicit
        scale = np.max(np.abs(reference[k]))
        assert scale > 0.0 and np.max(np.abs(compiled[k] - reference[k])) <= 1e-13 * scale


def test_drag_terms_refuse_what_numpy_refuses(both, monkeypatch):
    """A NaN height under sheltering, a NaN voidage and an inverted roughness layer are ValueErrors
    in either loops; a NaN velocity propagates as in the numpy body: NaN where it has NaN, the
    same bits elsewhere (a NaN's sign follows the operand order of a product, which the C compiler
    chooses, as numpy's SIMD loops do theirs)."""
    from coupling.coupler import grains
    inputs = drag_terms_inputs(20)
    bad = dict(inputs, y=inputs["y"].copy())
    bad["y"][7] = np.nan
    with pytest.raises(ValueError, match=r"shelter must have the shape \(20,\)"):
        both(lambda: call_drag_terms(grains.drag_terms, bad, "standard", 1.0, True, True))
    bad = dict(inputs, concentration=inputs["concentration"].copy())
    bad["concentration"][3] = np.nan
    with pytest.raises(ValueError, match="voidage must lie in"):
        both(lambda: call_drag_terms(grains.drag_terms, bad, "di_felice", 1.0, False, False))

    def inverted():
        return grains.drag_terms(inputs["velocity"], inputs["u_f"], inputs["v_f"], inputs["mean_u"], inputs["mean_v"],
                                 inputs["concentration"], 0.005, 1000.0, 1e-6, "reference", 1.0,
                                 (inputs["y"], 0.0, 0.005), None)

    with pytest.raises(ValueError, match="needs crest"):
        both(inverted)
    nan = dict(inputs, velocity=inputs["velocity"].copy())
    nan["velocity"][4] = np.nan
    monkeypatch.setattr(native, "_native", compiled_module())
    monkeypatch.setattr(native, "enabled", True)
    compiled = call_drag_terms(grains.drag_terms, nan, "reference", 1.0, True, True)
    reference = call_drag_terms(grains._drag_terms, nan, "reference", 1.0, True, True)
    for c, r in zip(compiled, reference):
        if r is not None:
            assert np.array_equal(np.isnan(c), np.isnan(r))
            assert_same_bits(np.where(np.isnan(r), 0.0, c), np.where(np.isnan(r), 0.0, r))
    assert np.isnan(compiled[0][4]) and np.isfinite(np.delete(compiled[0], 4)).all()


def test_the_compiled_drag_terms_refuse_other_arrays(monkeypatch):
    """The loop reads its inputs in place (no copy): another dtype or byte order is a TypeError,
    an array that is not C-contiguous numpy's ValueError, a missing concentration of the law "di_felice" a
    ValueError, never a wrong read."""
    from coupling.coupler import grains
    monkeypatch.setattr(native, "_native", compiled_module())
    monkeypatch.setattr(native, "enabled", True)
    inputs = drag_terms_inputs(10)
    with pytest.raises(TypeError, match="not float64"):
        call_drag_terms(grains.drag_terms, dict(inputs, mean_u=inputs["mean_u"].astype(np.float32)), "standard",
                        1.0, True, True)
    with pytest.raises(TypeError, match="not float64"):
        call_drag_terms(grains.drag_terms, dict(inputs, mass=np.arange(10)), "standard", 1.0, True, True)
    other_order = ">f8" if sys.byteorder == "little" else "<f8"
    with pytest.raises(TypeError, match="not float64"):
        call_drag_terms(grains.drag_terms, dict(inputs, y=inputs["y"].astype(other_order)), "standard", 1.0, True,
                        True)
    # this machine's order said (the engine's arrays are ctypes', "<d" here): read as they are
    def as_ctypes(value):
        out = np.ctypeslib.as_array((ctypes.c_double * value.size)()).reshape(value.shape)
        out[...] = value
        return out

    this_order = {key: as_ctypes(value) for key, value in inputs.items()}
    assert memoryview(this_order["velocity"]).format != "d"
    assert_same_bits(call_drag_terms(grains.drag_terms, this_order, "standard", 1.0, True, True)[1],
                     call_drag_terms(grains.drag_terms, inputs, "standard", 1.0, True, True)[1])
    with pytest.raises(ValueError, match="contiguous"):
        grains.drag_terms(inputs["velocity"], inputs["velocity"][:, 0], inputs["v_f"], inputs["mean_u"],
                          inputs["mean_v"], inputs["concentration"], 0.005, 1000.0, 1e-6, "standard", 1.0)
    with pytest.raises(ValueError, match="needs the concentration"):
        grains.drag_terms(inputs["velocity"], inputs["u_f"], inputs["v_f"], inputs["mean_u"], inputs["mean_v"], None,
                          0.005, 1000.0, 1e-6, "di_felice", 1.0)


@pytest.mark.parametrize("settings", [
    {"coupling": {"drag_integration": "explicit"}},
    {"particles": {"drag_law": "di_felice", "terminal_velocity": 0.3}},
    {"grains": 0},
], ids=["sheltered-explicit", "sheltered-di-felice-terminal", "no-grains"])
def test_the_drag_of_coupled_intervals_is_numpys_in_the_branches_the_fingerprint_misses(tmp_path, monkeypatch,
                                                                                         settings):
    """Three coupled intervals of the default case (a fixed rough bed, sheltered grains) in the
    branches of ``Coupler._drag`` that the runs of the bit-identity fingerprint do not take: each
    interval's compiled ``drag_terms`` against its numpy body on the same inputs (the compiled
    drag coefficients in both), to the bit."""
    from coupling.coupler import coupler as coupler_module
    from coupling.coupler import grains
    from coupling.kernels.drag import DragLaw
    from coupling.tools.common import resolve_case
    module = compiled_module()
    monkeypatch.setattr(native, "_native", module)
    monkeypatch.setattr(native, "enabled", True)
    monkeypatch.setattr(fluid_native, "enabled", True)
    sizes = []

    def checked(velocity, u_f, v_f, mean_u, mean_v, concentration, diameter, density, viscosity, law, *rest):
        compiled = grains.drag_terms(velocity, u_f, v_f, mean_u, mean_v, concentration, diameter, density, viscosity,
                                     law, *rest)
        reference = grains._drag_terms(velocity, u_f, v_f, mean_u, mean_v, concentration, diameter, density,
                                       viscosity, DragLaw.coerce(law), *rest)
        for k, (c, r) in enumerate(zip(compiled, reference)):
            if r is None:
                assert c is None, k
            else:
                assert_same_bits(c, r, k)
        drag_scale, sheltering, implicit = rest
        sizes.append((len(velocity), sheltering is not None, implicit is not None, drag_scale != 1.0))
        return compiled

    monkeypatch.setattr(coupler_module, "drag_terms", checked)
    settings = dict(settings)
    n = settings.pop("grains", 40)
    case = resolve_case(None).replace(domain={"length_x": 0.06, "width": 0.04}, bed={"settle_time": 0.02},
                                      run={"overlap": False}, **settings)
    with Liggghts(tmp_path / "log") as lmp, Coupler(case, lmp) as coupler:
        assert case.bed.sheltering and coupler.rough_wall
        if n:
            coupler.add_grains(n)
        for _ in range(3):
            coupler.step()
    implicit = case.coupling.drag_integration == "implicit" and n > 0
    assert sizes == [(n, True, implicit, bool(case.particles.terminal_velocity))] * 3


# -- steps 5-6 of a coupling interval on a grid of one column ----------------------------------

class BareCoupler(Coupler):
    """What of a coupler steps 5-6 read (``_stencils``, ``_set_fluid_sources``,
    ``_project_sources``, ``_add_turbulence_source``), without an engine or a fluid."""

    fluid_first = False  # an attribute, not the property (which asks the fluid)


class TwoRanks:
    """Two ranks holding the same grains: the sum over them doubles every cell total."""

    serial = False

    def sum(self, array):
        return array + array


class TamperingRanks:
    """One rank whose reduction hands back cell totals no projection gives (a negative volume,
    a volume above random close packing, NaN, a negative K, -0.0): what the cell tail makes of
    them is numpy's (whatever the shape of the totals, ``(ny, nx, m)`` or ``(ny, m)``)."""

    serial = True

    def __init__(self, changes):
        self.changes = changes

    def sum(self, array):
        out = np.array(array)
        flat = out.reshape(-1, out.shape[-1])
        for (cell, column), value in self.changes.items():
            flat[cell, column] = value
        return out


def bare_coupler(grid: Grid, two_way: bool, setup: bool, law: str, dispersion: bool, drag_scale: float,
                 started: bool, ranks=None) -> BareCoupler:
    from coupling.coupler.ranks import Ranks
    from coupling.coupler.sources import SourceAverage
    from coupling.tools.common import resolve_case
    from cfd.state import Sources

    case = resolve_case("default").replace(particles={"drag_law": law}, dispersion={"enabled": dispersion},
                                           coupling={"two_way": two_way})
    c = object.__new__(BareCoupler)
    c.case, c.grid, c.fluid_first, c.needs_setup, c.n_steps = case, grid, two_way, setup, 40
    c.grain_volume, c.drag_scale = case.particles.volume, drag_scale
    c.ranks = Ranks(None) if ranks is None else ranks
    shape = (grid.ny, grid.nx)
    c.source_average = SourceAverage(shape, 0.05, 0.002)
    rng = np.random.default_rng(11)
    if started:  # averages under way: the weight of the interval is 0.04
        c.source_average.volume = rng.uniform(0.0, 1e-7, shape)
        c.source_average.work = -rng.uniform(0.0, 1e-6, shape)
        c.source_average.started = True
    c.volumes = grid.volumes(0.04)
    c._minus_volumes, c._rho_volumes = -c.volumes, case.flow.density * c.volumes
    c.frozen_volume = np.zeros(shape)
    if grid.y_bottom < 0.0:  # a deposit reaching into the lowest cells
        c.frozen_volume[:4] = rng.uniform(0.3, 0.7, (4, 1)) * c.volumes[:4]
    c._clear_water = c.sources = Sources.zeros(grid)
    c.concentration = np.zeros(shape)
    return c


def steps_5_6_inputs(grid: Grid, n: int, sheltered: bool, law: str, dispersion: bool, seed: int = 12):
    """n grains in the lower half of the column and below it (the upper cells get no drag:
    K = 0, U_p where it is positive), some at faces, and their drag as ``Coupler._drag``
    leaves it (sheltered: the drag samples the fluid at a crest, with an explicit part)."""
    from coupling.coupler.coupler import _Drag, _Grains

    rng = np.random.default_rng(seed)
    y = rng.uniform(grid.y_bottom - 0.003, 0.5 * grid.depth, n)
    y[:min(n, 5)] = grid.y_faces[:min(n, 5)]
    crest = grid.y_faces[3] + 0.3 * grid.dy[3]
    y_drag = np.maximum(y, crest) if sheltered else y
    position = np.column_stack([rng.uniform(0.0, grid.length_x, n), y, rng.uniform(0.0, 0.04, n)])
    grains = _Grains(np.arange(n), np.arange(1, n + 1), position[:, 0], y, position, rng.normal(size=(n, 3)),
                     y_drag, None)
    fluctuation = rng.normal(size=(n, 2)) * 0.05 if dispersion else np.zeros((n, 2))
    shelter = np.where(y < crest, rng.uniform(0.2, 1.0, n), 1.0) if sheltered else np.ones(n)
    explicit = rng.normal(size=(n, 3)) * 1e-5 * (shelter < 1.0)[:, None] if sheltered else np.zeros((n, 3))
    drag = _Drag(rng.uniform(1e-4, 1e-3, n), rng.normal(size=(n, 3)) * 0.2, rng.normal(size=(n, 3)) * 1e-4,
                 rng.normal(size=(n, 3)) * 0.3, fluctuation, rng.uniform(0.36, 1.0, n) if law == "di_felice" else None,
                 np.zeros(n), shelter, explicit)
    return grains, drag


def steps_5_6(coupler: BareCoupler, grains, drag, work_later: bool) -> dict:
    """Every number steps 5-6 leave: the stencils, the weight, the sources, C, the averages
    and (``work_later``) the turbulence source added after them."""
    weights, drag_weights, a = coupler._project_sources(grains, drag, work_later=work_later)
    out = {"a": a, "index": weights.index, "weight": weights.weight, "drag_index": drag_weights.index,
           "drag_weight": drag_weights.weight, "same_stencil": drag_weights is weights,
           "concentration": np.array(coupler.concentration)}
    if work_later:
        out["S_k_later"] = np.array(coupler._add_turbulence_source(grains, drag, weights, a))
    out.update({f"sources_{name}": np.array(getattr(coupler.sources, name))
                for name in ("F_x", "F_y", "S_k", "C", "K", "U_p", "V_p")})
    average = coupler.source_average
    out.update(avg_volume=average.volume.copy(), avg_work=average.work.copy(), started=average.started)
    return out


BRANCHES = {  # two_way, setup, work_later, sheltered, dispersion, law, drag_scale, started, grid, n
    "two-way": (True, False, False, True, True, "standard", 1.0, True, "uniform", 150),
    "two-way, after a setup": (True, True, False, True, True, "standard", 1.0, True, "uniform", 150),
    "two-way, first interval": (True, True, False, False, True, "reference", 1.0, False, "stretched", 150),
    "two-way, work later": (True, False, True, True, True, "standard", 1.0, True, "uniform", 150),
    "two-way, work later, setup": (True, True, True, False, True, "di_felice", 1.7, True, "erodible", 150),
    "two-way, not sheltered": (True, False, False, False, True, "reference", 1.0, True, "stretched", 150),
    "two-way, no dispersion": (True, False, False, True, False, "standard", 1.0, True, "uniform", 150),
    "two-way, no dispersion, work later": (True, False, True, True, False, "standard", 1.0, True, "uniform", 150),
    "two-way, Di Felice, scaled drag, deposit": (True, False, False, False, True, "di_felice", 1.7, True,
                                                 "erodible", 150),
    "two-way, no grain": (True, False, False, False, True, "standard", 1.0, True, "uniform", 0),
    "two-way, no grain, work later": (True, True, True, True, True, "standard", 1.0, True, "uniform", 0),
    "two-way, one grain": (True, False, True, True, True, "di_felice", 1.0, True, "erodible", 1),
    "one-way": (False, False, False, True, True, "standard", 1.0, True, "uniform", 150),
    "one-way, deposit": (False, True, False, False, True, "di_felice", 1.7, False, "erodible", 150),
    "one-way, no dispersion": (False, False, False, False, False, "reference", 1.0, True, "stretched", 150),
    "one-way, no grain": (False, False, False, True, True, "standard", 1.0, True, "uniform", 0),
}


@pytest.mark.parametrize("ranks", [None, "two"], ids=["serial", "two ranks"])
@pytest.mark.parametrize("branch", BRANCHES)
def test_steps_5_6_of_one_column_equal_numpys(both, branch, ranks):
    """``Coupler._project_sources`` (and ``_add_turbulence_source``) on a grid of one column in
    its compiled loops (``native.source_cells``, ``source_block``, ``turbulence_source``) and
    in numpy's: every stencil, source field, average and weight the same to the bit, in every
    branch (two-way or one-way, after a setup or not, the work of the fluctuating drag now,
    later or not fed back, sheltered grains with a stencil of their own, the three drag laws,
    a scaled drag, a deposit, K = 0 cells, no grain), serial and with a sum over two ranks
    between the loops."""
    two_way, setup, work_later, sheltered, dispersion, law, drag_scale, started, grid_name, n = BRANCHES[branch]
    grid = GRIDS[grid_name]
    grains, drag = steps_5_6_inputs(grid, n, sheltered, law, dispersion)

    def run():
        coupler = bare_coupler(grid, two_way, setup, law, dispersion, drag_scale, started,
                               TwoRanks() if ranks == "two" else None)
        assert coupler._compiled_1dv == native.enabled
        return steps_5_6(coupler, grains, drag, work_later)

    compiled, reference = both(run)
    assert_same_bits(compiled, reference)
    if two_way and n > 1:  # the branch reached what it names
        K = reference["sources_K"]
        assert np.any(K > 0.0) and np.any(K == 0.0)
        assert reference["same_stencil"] is not sheltered
        assert np.any(reference["sources_S_k"] != 0.0) == (dispersion or started)


@pytest.mark.parametrize("two_way", [True, False], ids=["two-way", "one-way"])
def test_the_cell_tail_of_steps_5_6_is_numpys_for_any_totals(both, two_way):
    """Cell totals that no projection gives, handed back by the reduction over the ranks: a
    negative volume and one above random close packing (C clipped to [0, 0.64] as numpy's clip
    does), a K of -0.0 (no U_p: K is not > 0) and, one-way, a NaN volume (C NaN, as numpy's
    clip leaves it); two-way, a NaN or negative K is refused by the sources as numpy's are."""
    grid = GRIDS["uniform"]
    grains, drag = steps_5_6_inputs(grid, 60, True, "standard", True)
    changes = {(0, 3): -1e-7, (1, 3): 1.0, (2, 0): -0.0}
    if not two_way:
        changes[(3, 3)] = np.nan

    def run(tampering):
        coupler = bare_coupler(grid, two_way, False, "standard", True, 1.0, False, TamperingRanks(tampering))
        return steps_5_6(coupler, grains, drag, False)

    compiled, reference = both(lambda: run(changes))
    assert_same_bits(compiled, reference)
    C = reference["concentration"][:4, 0]
    assert C[0] == 0.0 and C[1] == 0.64 and (two_way or np.isnan(C[3]))
    if two_way:
        assert reference["sources_U_p"][2, 0] == 0.0
        for value, message in ((np.nan, "Sources.K holds non-finite"), (-1.0, "Sources.K has a minimum")):
            for enabled in (True, False):
                native.enabled = enabled  # both's monkeypatch restores it
                with pytest.raises(ValueError, match=message):
                    run({(2, 0): value})


def test_the_compiled_sources_loop_grows_its_stencil_arrays():
    """``native.source_cells`` given too small a span for the stencils (of the grains, then of
    their drag) grows them and gives what the right span gives."""
    compiled_module()
    grid = GRIDS["stretched"]
    grains, drag = steps_5_6_inputs(grid, 80, True, "di_felice", True)
    faces, folded, capacity = exchange.column_stencil_geometry(grid, 0.02)
    results = []
    for span in (capacity, 1):
        results.append(native.source_cells(
            faces, folded, grains.y, grains.y_drag, 0.02, grid.y_bottom, grid.depth, span, drag.coefficient,
            drag.target, drag.previous, drag.explicit, drag.u_mean_rel, drag.fluctuation, drag.voidage, True, False,
            native.WORK_COMPUTED, 0.99, 0.0125, 1e-7, "di_felice", 0.3, 0.4, 1e-6, 1.0))
    assert results[0][0].shape[0] > 1
    for a, b in zip(*results):
        assert_same_bits(a, b)
    with pytest.raises(ValueError, match="needs the voidage"):
        native.source_cells(faces, folded, grains.y, None, 0.02, grid.y_bottom, grid.depth, capacity,
                            drag.coefficient, drag.target, drag.previous, drag.explicit, drag.u_mean_rel,
                            drag.fluctuation, None, True, False, native.WORK_COMPUTED, 0.99, 0.0125, 1e-7,
                            "di_felice", 0.3, 0.4, 1e-6, 1.0)
    bad = drag.voidage.copy()
    bad[7] = 0.0
    with pytest.raises(ValueError, match="voidage must lie in"):
        native.source_cells(faces, folded, grains.y, None, 0.02, grid.y_bottom, grid.depth, capacity,
                            drag.coefficient, drag.target, drag.previous, drag.explicit, drag.u_mean_rel,
                            drag.fluctuation, bad, True, False, native.WORK_COMPUTED, 0.99, 0.0125, 1e-7,
                            "di_felice", 0.3, 0.4, 1e-6, 1.0)


def test_steps_5_6_take_the_drag_fields_as_they_come(both):
    """The compiled steps 5-6 read ``_Drag``'s arrays whatever their layout (here strided
    views, of Fortran-ordered arrays for the columns, as a drag step that fills one block could
    leave them):
    numpy's numbers to the bit."""
    from dataclasses import replace

    grid = GRIDS["uniform"]
    grains, drag = steps_5_6_inputs(grid, 90, True, "di_felice", True)

    def strided(a: np.ndarray) -> np.ndarray:
        view = np.zeros((a.shape[0], 2 * a.shape[1]), order="F")[:, ::2] if a.ndim > 1 else np.zeros(2 * a.size)[::2]
        view[...] = a
        assert not view.flags.c_contiguous
        return view

    drag = replace(drag, **{name: strided(getattr(drag, name)) for name in
                            ("coefficient", "target", "previous", "explicit", "u_mean_rel", "fluctuation", "voidage")})
    for work_later in (False, True):
        compiled, reference = both(lambda: steps_5_6(bare_coupler(grid, True, False, "di_felice", True, 1.0, True),
                                                     grains, drag, work_later))
        assert_same_bits(compiled, reference)


# -- the coupler's read of the grains, its drag hook and its exchange record ----------------------
def engine_view(values: np.ndarray, ctype) -> np.ndarray:
    """``values`` in a ctypes block, viewed as the engine wrapper views LIGGGHTS' per-atom arrays
    (``np.ctypeslib.as_array``: buffer format "<d" or "<i", not numpy's "d" or "i")."""
    block = (ctype * max(values.size, 1))()
    view = np.ctypeslib.as_array(block)[:values.size].reshape(values.shape)
    view[...] = values
    return view


class StandInEngine:
    """The per-atom arrays of a LIGGGHTS instance that the coupler reads (``atom_array``,
    ``fix_array``), held in ctypes blocks like the engine's."""

    def __init__(self, types, position, velocity, ids, hook):
        self.arrays = {"type": engine_view(types, ctypes.c_int), "x": engine_view(position, ctypes.c_double),
                       "v": engine_view(velocity, ctypes.c_double), "id": engine_view(ids, ctypes.c_int),
                       "drag": engine_view(hook, ctypes.c_double)}

    def atom_array(self, name):
        return self.arrays[name]

    def fix_array(self, name):
        return self.arrays[name]


class TwoRankComm:
    """A communicator of two ranks whose other rank holds the same numbers (``Allreduce``
    doubles them): the coupler's sums over the ranks must still be taken."""

    def Get_size(self):
        return 2

    def Get_rank(self):
        return 0

    def Allreduce(self, send, out, op):
        out[...] = send + send


class CouplerParts(Coupler):
    """A coupler without its phases: what ``_read_grains``, ``_write_drag`` and ``_record_exchange``
    read of it (the engine a ``StandInEngine``, the fluid's applied exchange made up)."""

    def __init__(self, engine, sheltering=True, crest=0.0015, nx=1, fluid_first=True, setup=False, comm=None,
                 applied=None):
        self.lmp = engine
        self.case = SimpleNamespace(domain=SimpleNamespace(length_x=0.06), bed=SimpleNamespace(sheltering=sheltering),
                                    particles=SimpleNamespace(diameter=0.002), dem=SimpleNamespace(timestep=2e-5))
        self.rough_wall = True
        self.dem = SimpleNamespace(y_origin=0.0137)
        self.bed_facts = SimpleNamespace(crest_level=crest + 0.0137, trough_level=float("nan"))
        self.ranks = Ranks(comm)
        self.grain_count = GrainCount()
        self.time = 0.0
        self.n_steps = 50
        self.needs_setup = setup
        self.grid = SimpleNamespace(nx=nx)
        self.volumes = np.linspace(1e-7, 3e-7, 40 * nx).reshape(40, nx)
        self.applied = applied
        self._fluid_first = fluid_first
        self.exchange_record = ExchangeRecord()

    @property
    def fluid_first(self):
        return self._fluid_first


def stand_in_engine(nlocal: int, mobile: int, seed: int = 5) -> StandInEngine:
    """``nlocal`` atoms of which ``mobile`` are mobile grains (the others bed grains, in between),
    at x all over and beyond the period (negative, exact multiples of it, -0.0, NaN) and heights
    about the crest of ``CouplerParts`` (some below it, some exactly at it, NaN)."""
    rng = np.random.default_rng(seed)
    types = np.full(nlocal, BED_TYPE, dtype=np.int32)
    types[rng.permutation(nlocal)[:mobile]] = MOBILE_TYPE
    position = np.column_stack([rng.uniform(-0.2, 0.2, nlocal), rng.uniform(0.0137, 0.02, nlocal),
                                rng.uniform(0.0, 0.04, nlocal)])
    special_x = [0.0, -0.0, 0.06, -0.06, 0.12, -0.18, 1e-300, -1e-300, np.nextafter(0.06, 0.0), np.nan, 1e17, -5e-324]
    k = min(nlocal, len(special_x))
    position[:k, 0] = special_x[:k]
    if nlocal > 20:
        position[12, 1] = 0.0137 + 0.0015  # at the crest (in fluid coordinates, to round-off)
        position[13, 1] = np.nan
    velocity = rng.normal(size=(nlocal, 3))
    ids = rng.permutation(np.arange(1, 3 * nlocal + 2))[:nlocal].astype(np.int32)
    hook = rng.normal(size=(nlocal, 3)) * 1e-4
    return StandInEngine(types, position, velocity, ids, hook)


GRAIN_FIELDS = ("rows", "ids", "x", "y", "position", "velocity", "y_drag")


@pytest.mark.parametrize("nlocal, mobile", [(0, 0), (30, 0), (1, 1), (30, 7), (400, 150), (3000, 2999)])
@pytest.mark.parametrize("sheltering, crest", [(False, 0.0015), (True, 0.0015), (True, -1.0)],
                         ids=["unsheltered", "sheltered", "all-above-the-crest"])
@pytest.mark.parametrize("comm", [None, TwoRankComm()], ids=["serial", "two-ranks"])
def test_reading_the_grains_equals_numpys(both, nlocal, mobile, sheltering, crest, comm):
    """``Coupler._read_grains`` (rows, ids, positions, velocities, x modulo the period, y above
    the fluid bed, where the drag samples the fluid) compiled and numpy's: the same arrays to the
    bit (dtypes, shapes, NaN and zeros' signs: numpy's remainder keeps the divisor's sign), y_drag
    the same object as y exactly when numpy's is (no grain sheltered below the crest), the
    grains counted over the ranks."""
    engine = stand_in_engine(nlocal, mobile)

    def run():
        parts = CouplerParts(engine, sheltering=sheltering, crest=crest, comm=comm)
        with np.errstate(invalid="ignore"):  # NaN % L
            grains = parts._read_grains()
        return grains, parts.grain_count.expected

    (compiled, count_c), (reference, count_n) = both(run)
    for name in GRAIN_FIELDS:
        assert_same_bits(getattr(compiled, name), getattr(reference, name), name)
    assert (compiled.y_drag is compiled.y) == (reference.y_drag is reference.y)
    below = sheltering and bool((reference.y < CouplerParts(engine, crest=crest).roughness_layer[0]).any())
    assert (reference.y_drag is reference.y) == (not below)
    assert below == (sheltering and crest > 0.0 and mobile > 20) or mobile <= 20
    assert compiled.hook is engine.arrays["drag"] and count_c == count_n == (2 if comm else 1) * mobile
    if mobile > 20:  # the special values went through
        assert np.isnan(reference.x).any() and np.signbit(reference.x[reference.x == 0.0]).sum() == 0


def drag_of(grains, seed: int = 8, lift: bool = True, sheltered: bool = True) -> SimpleNamespace:
    """A made-up drag of the grains (``coupler._Drag``'s fields that the hook and the record read):
    zeros of either sign in the target (0.0 - t_z is not -t_z there), sheltered grains."""
    rng = np.random.default_rng(seed)
    n = len(grains.ids)
    target = rng.normal(size=(n, 3))
    target[::5, 2] = 0.0
    target[1::5, 2] = -0.0
    shelter = rng.uniform(0.0, 1.0, n) if sheltered else np.ones(n)
    explicit = rng.normal(size=(n, 3)) * 1e-5 if sheltered else np.zeros((n, 3))
    if sheltered:
        explicit[::5, 2] = -0.0  # (0.0 - 0.0) beta - 0.0 is +0.0; -t_z beta - 0.0 would be -0.0
    return SimpleNamespace(coefficient=rng.uniform(1e-5, 1e-3, n), target=target,
                           previous=grains.hook[grains.rows], fluctuation=rng.normal(size=(n, 2)) * 0.01,
                           lift=rng.normal(size=n) * 1e-6 if lift else np.zeros(n), shelter=shelter, explicit=explicit)


def seen_by(n: int, layout: str, seed: int = 9) -> np.ndarray:
    """The fluid velocity (n, 2) the grains see, in the layouts the coupler makes it: the
    transposed gather of the two-way fluid, the stacked columns of one-way runs, the 1DV zeros."""
    rng = np.random.default_rng(seed)
    if layout == "gathered":
        return rng.uniform(0.0, 0.6, (2, n)).T
    if layout == "stacked":
        return np.column_stack([rng.uniform(0.0, 0.6, n), rng.normal(size=n) * 1e-3])
    seen = np.zeros((n, 2))
    seen[:, 0] = rng.uniform(0.0, 0.6, n)
    return seen


@pytest.mark.parametrize("mobile", [0, 1, 150])
@pytest.mark.parametrize("setup", [False, True], ids=["held", "setup"])
@pytest.mark.parametrize("layout", ["gathered", "stacked", "1dv"])
@pytest.mark.parametrize("lift, sheltered", [(False, False), (True, True)], ids=["plain", "lift-sheltered"])
def test_writing_the_drag_equals_numpys(both, mobile, setup, layout, lift, sheltered):
    """``Coupler._write_drag`` compiled and numpy's: the drag, the impulse of the interval (a
    setup's, or velocity Verlet's half-kick of the previous drag) and the whole drag hook after
    it (the grains' rows written with the lift, the others untouched) the same to the bit."""

    def run():
        engine = stand_in_engine(400, mobile)
        parts = CouplerParts(engine, setup=setup)
        grains = parts._read_grains()
        drag = drag_of(grains, lift=lift, sheltered=sheltered)
        parts._write_drag(grains, drag, seen_by(mobile, layout))
        return drag.force, drag.impulse, np.array(engine.arrays["drag"])

    compiled, reference = both(run)
    for name, c, r in zip(("force", "impulse", "hook"), compiled, reference):
        assert_same_bits(c, r, name)
    force, impulse, hook = reference
    assert force.shape == impulse.shape == (mobile, 3)
    before = stand_in_engine(400, mobile)
    others = before.arrays["type"] != MOBILE_TYPE
    assert_same_bits(hook[others], before.arrays["drag"][others], "the other rows")


def applied_exchange(nx: int, layout: str) -> AppliedExchange:
    """A made-up applied exchange of a 40-cell column (or two), C-contiguous or not."""
    rng = np.random.default_rng(nx)
    force_x = rng.normal(size=(40, nx)) * 10.0 ** rng.uniform(-6, 6, (40, nx))
    force_y = rng.normal(size=(40, nx)) * 10.0 ** rng.uniform(-6, 6, (40, nx))
    if layout == "transposed":
        force_x = np.ascontiguousarray(force_x.T).T
    return AppliedExchange(force_x=force_x, force_y=force_y if nx > 1 else np.zeros((40, 1)), U_drag=None,
                           V_drag=None, dt=1e-3)


SAMPLE_FIELDS = ("ids", "x", "y", "z", "u", "v", "w", "fluid_u", "fluid_v", "drag")


@pytest.mark.parametrize("mobile", [0, 1, 9, 150])
@pytest.mark.parametrize("fluid_first, nx, applied", [(True, 1, "contiguous"), (True, 2, "contiguous"),
                                                      (True, 2, "transposed"), (False, 1, None)],
                         ids=["two-way-1dv", "two-way-2d", "two-way-2d-transposed", "one-way"])
@pytest.mark.parametrize("comm", [None, TwoRankComm()], ids=["serial", "two-ranks"])
def test_recording_the_exchange_equals_numpys(both, mobile, fluid_first, nx, applied, comm):
    """``Coupler._record_exchange`` compiled and numpy's, over two intervals: the sample's arrays
    (the sample's own, not views of the grains' arrays), the impulses of both phases (summed
    over the ranks), the components and the exchange record the same to the bit."""
    def run():
        parts = CouplerParts(stand_in_engine(400, mobile), nx=nx, fluid_first=fluid_first, comm=comm,
                             applied=applied and applied_exchange(nx, applied))
        samples = []
        for interval in range(2):
            grains = parts._read_grains()
            drag = drag_of(grains, seed=interval)
            seen = seen_by(mobile, "gathered" if nx > 1 else "1dv", seed=interval)
            parts._write_drag(grains, drag, seen)
            parts._record_exchange(grains, drag, seen)
            samples.append((parts.sample, parts.exchange))
            for name in ("velocity", "position", "x"):  # the grains' arrays go; the sample's stay
                getattr(grains, name)[...] = np.nan
        return samples, parts.exchange_record.state_dict()

    (compiled, record_c), (reference, record_n) = both(run)
    for (sample_c, exchange_c), (sample_n, exchange_n) in zip(compiled, reference):
        for name in SAMPLE_FIELDS:
            assert_same_bits(getattr(sample_c, name), getattr(sample_n, name), name)
        assert_same_bits(exchange_c.particles, exchange_n.particles, "particles")
        assert exchange_c.components == exchange_n.components == (2 if nx > 1 else 1)
        if fluid_first:
            assert_same_bits(exchange_c.fluid, exchange_n.fluid, "fluid")
        else:
            assert exchange_c.fluid is exchange_n.fluid is None
    assert_same_bits(record_c, record_n, "record")
    assert record_n["intervals"] == (2 if fluid_first else 0)
    if mobile:
        assert not np.isnan(reference[0][0].u).any() and not np.isnan(reference[0][0].z).any()


@pytest.mark.parametrize("n", list(range(0, 301)) + [1000, 5000])
def test_the_impulse_summed_over_the_grains_adds_them_in_turn_as_numpy(both, n):
    """``impulse[:, :2].sum(axis=0)`` of an (n, 3) array: numpy's reduction over the rows runs its
    inner loop along the two columns and adds the rows in turn to 0.0 (not the pairwise sum of a
    contiguous vector, which differs from it in the last bits beyond 8 values); the compiled
    record adds them so, to the bit at every n (values of 16 decades, so that any other order
    shows)."""
    rng = np.random.default_rng(n)
    impulse = rng.normal(size=(n, 3)) * 10.0 ** rng.uniform(-8, 8, (n, 3))
    in_turn = []
    for c in range(2):
        total = 0.0
        for value in impulse[:, c].tolist():
            total += value
        in_turn.append(total)
    assert_same_bits(impulse[:, :2].sum(axis=0), np.array(in_turn))
    velocity, position = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    seen, fluctuation, shelter = rng.normal(size=(n, 2)), rng.normal(size=(n, 2)), rng.uniform(0.0, 1.0, n)
    *sample, summed = native.record_exchange(velocity, position, seen, shelter, fluctuation, impulse)
    assert_same_bits(summed, np.array(in_turn))
    assert_same_bits(np.array(sample), np.concatenate([velocity.T, position[:, 2:].T,
                                                       (seen * shelter[:, None] + fluctuation).T]))


def test_pairwise_sums_would_differ_from_the_impulse_sum():
    """The sums of the test above tell the orders apart: numpy's pairwise sum of a contiguous
    column differs from its in-turn axis-0 reduction for most of these n."""
    differing = 0
    for n in range(9, 301):
        rng = np.random.default_rng(n)
        impulse = rng.normal(size=(n, 3)) * 10.0 ** rng.uniform(-8, 8, (n, 3))
        differing += impulse[:, 0].copy().sum() != impulse[:, :2].sum(axis=0)[0]
    assert differing > 100


def test_the_compiled_hook_and_record_refuse_what_they_do_not_know():
    """Arrays of another dtype or shape are refused (TypeError, ValueError), rows outside the
    hook are an IndexError, with the hook untouched."""
    module = compiled_module()
    n = 4
    good = dict(seen=np.zeros((n, 2)), target=np.zeros((n, 3)), coefficient=np.ones(n), explicit=np.zeros((n, 3)),
                lift=np.zeros(n), previous=np.zeros((n, 3)))
    hook = np.zeros((6, 3))

    def write(rows=np.arange(n), **change):
        arrays = {**good, **change}
        module.write_drag(*arrays.values(), 50, 2e-5, False, np.asarray(rows, dtype=np.intp), hook,
                          np.empty((n, 3)), np.empty((n, 3)))

    with pytest.raises(TypeError, match="target: float64 expected"):
        write(target=np.zeros((n, 3), dtype=np.float32))
    with pytest.raises(ValueError, match=r"seen: shape \(4, 2\) expected"):
        write(seen=np.zeros((n, 3)))
    with pytest.raises(IndexError, match="outside the drag hook"):
        write(rows=[0, 1, 2, 6])
    assert not hook.any()
    with pytest.raises(TypeError, match="types: int32 expected"):
        native.read_grains(np.zeros(3, dtype=np.int64), np.zeros((3, 3)), np.zeros((3, 3)),
                           np.zeros(3, dtype=np.int32), MOBILE_TYPE, 0.06, 0.0, None)
