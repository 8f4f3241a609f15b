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
from coupling.config.case import Case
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


def test_eddy_fluctuations_equal_numpys(both):
    """Two eddy-dispersion streams of one seed, over 50 intervals in which eddies expire and
    grains come and go: the same draws, fluctuations and lifetimes to the bit (the loop is
    arithmetic and sqrt only)."""
    from coupling.config.settings import DispersionConfig
    from coupling.kernels.dispersion import EddyDispersion

    rng = np.random.default_rng(8)
    steps = []
    for _ in range(50):
        ids = np.sort(rng.choice(np.arange(1, 400), 150, replace=False)).astype(np.int32)
        k, eps = rng.uniform(0.0, 1e-2, 150), rng.uniform(1e-3, 1.0, 150)
        k[:3] = 0.0  # no turbulence: no correlation
        steps.append((ids, k, eps, rng.uniform(0.0, 1e-4, 150), rng.uniform(-5.0, 50.0, 150)))

    def run():
        dispersion = EddyDispersion(5, DispersionConfig())
        out = [np.concatenate(dispersion.sample(*step, 1e-3)) for step in steps]
        state = dispersion.state_dict()
        return np.array(out), state

    (compiled, state_c), (reference, state_n) = both(run)
    assert np.array_equal(compiled, reference)
    for key in ("ids", "r_u", "r_2", "remaining_lifetime"):
        assert np.array_equal(state_c[key], state_n[key]), key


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


class TwoRanks:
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
@pytest.mark.parametrize("comm", [None, TwoRanks()], ids=["serial", "two-ranks"])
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
@pytest.mark.parametrize("comm", [None, TwoRanks()], ids=["serial", "two-ranks"])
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
