"""The compiled loop of the 1DV fluid step's k and eps (``cfd/_native.c``) against the numpy step.

Each test takes steps of :class:`cfd.solver.FlowModel` from one state twice, with the compiled
loop and with numpy's (``cfd.native.enabled`` switched), and bounds the difference:

- U is the momentum step's, which both share: equal to the bit;
- k and eps: the loop does numpy's +, -, *, / and comparisons in numpy's order, and solves the
  tridiagonal systems as LAPACK's dgtsv does; only its log and pow (log_mean of the
  diffusivities, the smooth wall's log law, the power-law gradient weight of eps, k^1.5 of the
  length-scale limits) are the C library's, which may differ from numpy's vectorised ones in
  the last bit. One step carries an ulp of the weight through one diagonally dominant solve:
  1e-14 relative (45 ulp) bounds it with room; a term coded wrong (a sign, a factor, a face
  average) moves k or eps by more than 1e-6 over these steps.

Where a C compiler and the Python headers are present the loop must be built (the test of
``tests/test_kernels_native.py`` fails otherwise); here it is skipped where it is not.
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
    worst = {"k": 0.0, "eps": 0.0, "u_star": 0.0}
    for step in range(60):  # from the initial guess through the fast transient
        before = model.state
        sources = dense_sources(grid, step) if dense else None
        results = {}
        for compiled in (True, False):
            monkeypatch.setattr(native, "enabled", compiled)
            model.set_state(before)
            state = model.advance(1e-3, sources)
            results[compiled] = (state, model._bed_shear_velocity())
        (new, u_new), (ref, u_ref) = results[True], results[False]
        assert np.array_equal(new.U, ref.U) and np.array_equal(new.V, ref.V) and new.time == ref.time
        for field in ("k", "eps"):
            a, b = getattr(new, field), getattr(ref, field)
            worst[field] = max(worst[field], float(np.max(np.abs(a - b) / np.abs(b))))
        worst["u_star"] = max(worst["u_star"], float(np.max(np.abs(u_new - u_ref) / np.abs(u_ref))))
    assert max(worst.values()) <= BOUND, worst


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

