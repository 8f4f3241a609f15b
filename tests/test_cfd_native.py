"""The compiled loops of the 1DV fluid step (``cfd/_native.c``) against the numpy step.

Each test takes steps of :class:`cfd.solver.FlowModel` from one state twice, with the compiled
loops and with numpy's (``cfd.native.enabled`` switched), and bounds the difference of U, the
force the momentum equation applied, the momentum terms (Gamma, its face values, the wall
drag coefficient), k, eps and the wall's u*:

- the loops do numpy's +, -, *, / and comparisons in numpy's order, and solve the tridiagonal
  systems as LAPACK's dgtsv does; only their log and pow (the log mean of the diffusivities,
  the smooth wall's log law, the power-law gradient weight of eps, k^1.5 of the length-scale
  limits) are the C library's, which may differ from numpy's vectorised ones in the last bit;
- one step carries such an ulp through one diagonally dominant solve: 1e-14 relative (45 ulp)
  bounds it with room (measured: 4e-16 of the largest value, 1.1e-15 for the applied force,
  a difference of two drag terms in the deposit);
- a term coded wrong (a sign, a factor, a face average) moves the fields by more than 1e-6
  over these steps.

The test of ``tests/test_kernels_native.py`` fails where a C compiler and the Python headers
are present but the loops were not built; here the tests are skipped where they are not.
"""

from __future__ import annotations

import numpy as np
import pytest

from cfd import native
from cfd.config import FlowConfig
from cfd.grid import Grid
from cfd.solver import FlowModel
from cfd.state import Sources

BOUND = 1e-14

pytestmark = pytest.mark.skipif(not native.available, reason="cfd._native is not built: the numpy step runs")


def dense_sources(grid: Grid, step: int, rate: float = 10.0, density: float = 1000.0, dt: float = 1e-3) -> Sources:
    """A deposit below a dilute layer: C up to 0.6, the drag coefficient K of the cell such
    that K dt/(rho alpha) reaches ``rate`` in the deposit, a particle k source of either sign."""
    y = grid.y_centres - grid.y_bottom
    C = (0.6 * np.exp(-y / 0.004))[:, None]
    K = rate * density * (1.0 - C) / dt * (C / 0.6) ** 2
    S_k = (2e-3 * np.sin(step + 300.0 * y))[:, None] * C
    return Sources(F_x=np.zeros_like(C), F_y=np.zeros_like(C), S_k=S_k, C=C, K=K, U_p=np.full_like(C, 0.3))


CASES = {
    "rough wall, clear water, damped lid": (Grid(length_x=0.1, nx=1, depth=0.04, ny=30, stretching=1.05),
                                            FlowConfig(slope=0.01, depth=0.04), False),
    "rough wall, dense layer, symmetric lid": (Grid(length_x=0.1, nx=1, depth=0.04, ny=32),
                                               FlowConfig(slope=0.02, depth=0.04, surface="symmetry"), True),
    "no-slip bottom in a deposit": (Grid(length_x=0.1, nx=1, depth=0.05, ny=48, y_bottom=-0.01),
                                    FlowConfig(slope=0.035, depth=0.05, bed="no_slip"), True),
}


@pytest.mark.parametrize("name", CASES)
def test_a_1dv_step_is_numpys_within_the_bound(name, monkeypatch):
    grid, config, dense = CASES[name]
    monkeypatch.setattr(native, "enabled", False)
    model = FlowModel(grid, config)
    worst = {}
    for step in range(60):  # from the initial guess through the fast transient
        before = model.state
        sources = dense_sources(grid, step) if dense else None
        results = {}
        for compiled in (True, False):
            monkeypatch.setattr(native, "enabled", compiled)
            model.set_state(before)
            model._state_momentum = None  # the momentum terms of the state before, computed afresh
            terms = model.momentum_terms()
            state, applied = model.advance_with_exchange(1e-3, sources)
            results[compiled] = (state, applied, model.bed_shear_velocity(), terms)
        (new, applied, u_new, terms), (ref, applied_ref, u_ref, terms_ref) = results[True], results[False]
        assert np.array_equal(new.V, ref.V) and np.array_equal(new.P, ref.P) and new.time == ref.time
        pairs = {"U": (new.U, ref.U), "k": (new.k, ref.k), "eps": (new.eps, ref.eps), "u_star": (u_new, u_ref),
                 "force_x": (applied.force_x, applied_ref.force_x), "U_drag": (applied.U_drag, applied_ref.U_drag),
                 "gamma": (terms[0], terms_ref[0]), "gamma_corner": (terms[1], terms_ref[1]),
                 "c_wall": (terms[2], terms_ref[2])}
        for field, (a, b) in pairs.items():
            assert a.shape == b.shape, field
            scale = np.max(np.abs(b))
            worst[field] = max(worst.get(field, 0.0), float(np.max(np.abs(a - b)) / scale) if scale > 0 else 0.0)
        for field in ("force_y", "V_drag"):
            assert np.array_equal(getattr(applied, field), getattr(applied_ref, field))
    assert max(worst.values()) <= BOUND, worst


@pytest.mark.parametrize("name", [name for name in CASES if CASES[name][1].bed == "rough_wall"])
def test_the_rough_wall_u_star_kept_with_a_compiled_step_is_the_wall_functions_to_the_bit(name):
    """``bed_shear_velocity`` returns the u* the compiled step computed (kept with the state);
    the coupler's field cache takes it for the wall's dU/dy (``FluidFieldCache``) in place of
    ``wall_shear_velocity(state.U[0])``, so over a rough wall the two must be the same bits
    (kappa U_1 / ln(30 y_1/k_s), the log taken once by numpy in both)."""
    grid, config, dense = CASES[name]
    model = FlowModel(grid, config)
    for step in range(20):
        model.advance(1e-3, dense_sources(grid, step) if dense else None)
        kept = model.bed_shear_velocity()
        assert kept is model._state_u_star[1]  # the step's own, not computed afresh
        assert np.array_equal(kept, model.wall_shear_velocity(model.state.U[0]))


def test_the_compiled_step_is_not_used_with_more_than_one_column(monkeypatch):
    """nx > 1 runs the numpy step whatever the switch: the same bits."""
    grid = Grid(length_x=0.1, nx=4, depth=0.04, ny=16)
    states = []
    for compiled in (True, False):
        monkeypatch.setattr(native, "enabled", compiled)
        model = FlowModel(grid, FlowConfig(slope=0.01, depth=0.04))
        for _ in range(5):
            model.advance(1e-3)
        states.append(model.state)
    assert all(np.array_equal(getattr(states[0], f), getattr(states[1], f)) for f in ("U", "V", "k", "eps", "P"))



def _outcome(block: np.ndarray) -> str:
    """What ``Sources.from_block`` makes of a copy of ``block`` (with its strides)."""
    copy = np.empty_like(block, order="K") if block.flags.c_contiguous else np.zeros(block.shape + (2,))[..., 0]
    copy[...] = block
    try:
        Sources.from_block(copy)
    except ValueError as error:
        return str(error)
    return "accepted"


def test_the_sources_checks_are_numpys(monkeypatch):
    """``Sources`` checks its block in one compiled loop (``native.sources_pass``) when enabled:
    it accepts what numpy's checks accept and leaves the rest to them, which name what fails:
    a NaN or an infinity in any field, C below 0 or above 0.64, K below 0 (-0.0 and the bounds
    themselves pass), a block of no cell (numpy's minimum of nothing); a block that is not
    contiguous goes to numpy's checks."""
    rng = np.random.default_rng(3)
    good = rng.normal(size=(7, 6, 2))
    good[3] = rng.uniform(0.0, 0.5, size=(6, 2))
    good[4] = rng.uniform(0.0, 50.0, size=(6, 2))
    blocks = {"good": good}
    for row in range(7):
        for value in (np.nan, np.inf, -np.inf):
            blocks[f"row {row} {value}"] = good.copy()
            blocks[f"row {row} {value}"][row, 4, 1] = value
    for row, value in ((3, -0.1), (3, 0.7), (3, -0.0), (3, 0.64), (3, 0.0), (4, -1e-300), (4, -0.0), (4, 0.0)):
        blocks[f"row {row} {value}"] = good.copy()
        blocks[f"row {row} {value}"][row, 5, 0] = value
    blocks["no cell"] = np.zeros((7, 0, 1))
    blocks["strided"] = np.zeros((7, 6, 2, 2))[..., 0]
    blocks["strided"][3, 2, 1] = 0.9
    accepted = {"good", "row 3 -0.0", "row 3 0.64", "row 3 0.0", "row 4 -0.0", "row 4 0.0"}
    for name, block in blocks.items():
        outcomes = []
        for enabled in (True, False):
            monkeypatch.setattr(native, "enabled", enabled)
            outcomes.append(_outcome(block))
        assert outcomes[0] == outcomes[1], name
        assert (outcomes[0] == "accepted") == (name in accepted), (name, outcomes[0])
        if block.flags.c_contiguous:
            assert native.sources_pass(block, 3, 4, 0.64) == (name in accepted), name
