"""The volume-averaged fluid equations and the semi-implicit drag (DESIGN 3), fluid alone.

- C = 0, K = 0 is clear water: the path of ``bedload clearwater`` (no sources) and explicit
  zero sources with a drag target U_p that K = 0 must switch off give the same solution to
  round-off, and it satisfies the clear-water balance u*^2 = g h i_b.
- A uniform fluid fraction factors out of every term (inertia, stresses, wall, body force).
- (In a deposit the steady balance alpha_1 u*^2 = g i_b int alpha dy + int F_x/rho dy, the
  exchange not divided by alpha: tests/test_cfd_sources.py.)
- The drag K (U_p - U) is implicit: stable at K dt/(rho alpha) = 10 and 1000, and a column
  held by a uniform K in a frozen packing converges to the seepage velocity.
"""

import numpy as np
import pytest

from cfd import diagnostics
from cfd.clearwater import clearwater_json
from cfd.config import FlowConfig
from cfd.grid import Grid
from cfd.solver import FlowModel
from cfd.state import Sources

SLOPE, DEPTH = 0.03, 0.0385


def _zeros(grid):
    return np.zeros((grid.ny, grid.nx))


def test_zero_concentration_is_clear_water_to_round_off():
    grid = Grid(length_x=0.385, nx=1, depth=DEPTH, ny=32)
    config = FlowConfig(slope=SLOPE, depth=DEPTH)
    clear = FlowModel(grid, config).solve_steady(tol=1e-10)
    z = _zeros(grid)
    junk_target = np.full_like(z, 3.0)  # must not act: K = 0
    zero = FlowModel(grid, config).solve_steady(Sources(F_x=z, F_y=z, S_k=z, C=z, K=z, U_p=junk_target),
                                                tol=1e-10)
    for name in ("U", "k", "eps"):
        a, b = getattr(clear, name), getattr(zero, name)
        assert np.max(np.abs(a - b)) <= 1e-14 * np.max(np.abs(a))
    # the clear-water solution through the command's path, and its analytic balance
    numbers = clearwater_json(SLOPE, DEPTH, ny=32)
    U_m = diagnostics.depth_mean_velocity(grid, zero.U, config)
    assert U_m == pytest.approx(numbers["U_mean"], rel=1e-6)
    u_star = diagnostics.bed_shear_velocity(grid, zero.U, config)[0]
    assert u_star**2 == pytest.approx(9.81 * DEPTH * SLOPE, rel=1e-6)


def test_uniform_fluid_fraction_factors_out():
    grid = Grid(length_x=0.385, nx=1, depth=DEPTH, ny=32)
    config = FlowConfig(slope=SLOPE, depth=DEPTH)
    clear = FlowModel(grid, config).solve_steady(tol=1e-10)
    z = _zeros(grid)
    packed = FlowModel(grid, config).solve_steady(Sources(F_x=z, F_y=z, S_k=z, C=z + 0.3), tol=1e-10)
    for name in ("U", "k", "eps"):
        a, b = getattr(clear, name), getattr(packed, name)
        assert np.max(np.abs(a - b)) <= 1e-8 * np.max(np.abs(a))


def _packed_column(ratio: float):
    """A no-slip column entirely in a frozen packing (C = 0.6) held by a uniform K with
    K dt/(rho alpha) = ratio at dt = 0.01 s."""
    grid = Grid(length_x=0.1, nx=1, depth=DEPTH, ny=32, y_bottom=-0.01)
    config = FlowConfig(slope=SLOPE, depth=DEPTH, bed="no_slip")
    alpha, dt = 0.4, 0.01
    K = ratio * 1000.0 * alpha / dt
    z = _zeros(grid)
    return grid, config, alpha, dt, K, Sources(F_x=z, F_y=z, S_k=z, C=z + 1.0 - alpha, K=z + K)


@pytest.mark.parametrize("ratio", [10.0, 1000.0])
def test_implicit_drag_is_stable_and_reaches_the_seepage_velocity(ratio):
    grid, config, alpha, dt, K, src = _packed_column(ratio)
    model = FlowModel(grid, config)
    U0 = float(np.max(model.state.U))
    for _ in range(400):
        state, applied = model.advance_with_exchange(dt, src)
        assert np.all(np.isfinite(state.U)) and np.max(np.abs(state.U)) <= U0
    # seepage: alpha g sin(theta) = (K/rho) U away from the walls (Darcy with the drag of K);
    # the viscous (Brinkman) layer has thickness sqrt(alpha nu rho / K) < 0.1 mm here
    seepage = alpha * 9.81 * SLOPE * 1000.0 / K
    mid = grid.ny // 2
    assert state.U[mid, 0] == pytest.approx(seepage, rel=1e-6)
    # the applied force is minus the drag of the velocity the implicit term used
    assert np.allclose(applied.force_x, -K * applied.U_drag, rtol=1e-14, atol=0.0)
