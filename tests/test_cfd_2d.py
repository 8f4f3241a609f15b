"""2-D periodic model: reduction to the 1DV model, divergence-free projection, checkpoints."""

import numpy as np
import pytest

from cfd.config import FlowConfig
from cfd.grid import Grid
from cfd.linalg import PoissonSolver, solve_tridiagonal
from cfd.operators import divergence
from cfd.solver import FlowModel
from cfd.state import FlowState, Sources

DEPTH = 0.0385


def test_uniform_sources_give_the_1dv_solution():
    config = FlowConfig(slope=0.03, depth=DEPTH)
    g1 = Grid(length_x=0.2, nx=1, depth=DEPTH, ny=24)
    g8 = Grid(length_x=0.2, nx=8, depth=DEPTH, ny=24)
    m1, m8 = FlowModel(g1, config), FlowModel(g8, config)
    lower = (g1.y_centres < 0.2 * DEPTH)[:, None]
    f1 = np.where(lower, -50.0, 0.0)
    s1 = Sources(F_x=f1, F_y=-10.0 * np.ones_like(f1), S_k=-0.1 * f1 / 50, C=0.05 * lower)
    s8 = Sources(F_x=np.repeat(f1, 8, 1), F_y=np.repeat(s1.F_y, 8, 1),
                 S_k=np.repeat(s1.S_k, 8, 1), C=np.repeat(s1.C, 8, 1))
    for _ in range(100):
        a, b = m1.advance(1e-3, s1), m8.advance(1e-3, s8)
    # 1e-8 relative asked; x-differences of identical columns vanish exactly.
    for name in ("U", "k", "eps"):
        ref = getattr(a, name)
        assert np.max(np.abs(getattr(b, name) - ref)) <= 1e-8 * np.max(np.abs(ref))
    assert np.max(np.abs(b.V)) <= 1e-8 * np.max(np.abs(a.U))
    assert np.all(a.V == 0.0) and np.all(a.P == 0.0)  # 1DV: no V, no pressure


def test_x_varying_source_is_divergence_free_and_periodic():
    grid = Grid(length_x=0.2, nx=16, depth=DEPTH, ny=24)
    config = FlowConfig(slope=0.03, depth=DEPTH)
    model = FlowModel(grid, config)
    x, y = grid.x_centres[None, :], grid.y_centres[:, None]
    F = np.where(y < 0.2 * DEPTH, -300.0 * np.sin(2 * np.pi * x / grid.length_x), 0.0)
    z = np.zeros_like(F)
    src = Sources(F_x=F, F_y=z, S_k=z, C=z)
    dt = min(1e-3, model.stable_time_step())
    for _ in range(200):
        state = model.advance(dt, src)
    div = divergence(grid, state.U, state.V)
    # direct Poisson solve: divergence at round-off relative to U/dx
    assert np.max(np.abs(div)) < 1e-10 * np.max(np.abs(state.U)) / grid.dx
    assert np.max(np.abs(state.V)) > 1e-5  # the source really makes a 2-D flow
    # periodic response to a periodic forcing: the U deviation from its x-mean
    # is carried by the forcing's wavenumber (> 95 % of its x-variance).
    dev_hat = np.fft.rfft(state.U - state.U.mean(axis=1, keepdims=True), axis=1)
    energy = np.sum(np.abs(dev_hat) ** 2, axis=0)
    assert energy[1] > 0.95 * energy[1:].sum()
    assert np.all(state.k > 0.0)


def test_poisson_solver_inverts_the_discrete_laplacian():
    grid = Grid(length_x=0.1, nx=8, depth=0.04, ny=12, stretching=1.1)
    rng = np.random.default_rng(1)
    phi = rng.normal(size=(grid.ny, grid.nx))
    dyc = np.diff(grid.y_centres)[:, None]
    gy = np.zeros((grid.ny + 1, grid.nx))
    gy[1:-1] = (phi[1:] - phi[:-1]) / dyc
    gx = (phi - np.roll(phi, 1, axis=1)) / grid.dx
    lap = divergence(grid, gx, gy)
    sol = PoissonSolver(grid).solve(lap)
    sol -= (sol - phi).mean()
    assert np.allclose(sol, phi, atol=1e-9)


def test_tridiagonal_matches_dense_solve():
    rng = np.random.default_rng(0)
    n, m = 10, 3
    lo, up = rng.uniform(-1, 0, (n, m)), rng.uniform(-1, 0, (n, m))
    di = 2.5 + rng.uniform(0, 1, (n, m))
    rhs = rng.normal(size=(n, m))
    x = solve_tridiagonal(lo, di, up, rhs)
    for i in range(m):
        A = np.diag(di[:, i]) + np.diag(lo[1:, i], -1) + np.diag(up[:-1, i], 1)
        assert np.allclose(A @ x[:, i], rhs[:, i], atol=1e-12)


def test_checkpoint_round_trip_continues_identically():
    grid = Grid(length_x=0.2, nx=4, depth=DEPTH, ny=16)
    config = FlowConfig(slope=0.03, depth=DEPTH)
    a = FlowModel(grid, config)
    for _ in range(5):
        a.advance(1e-3)
    saved = a.state_dict()
    b = FlowModel(grid, config)
    b.load_state_dict(saved)
    sa, sb = a.advance(1e-3), b.advance(1e-3)
    assert np.array_equal(sa.U, sb.U) and np.array_equal(sa.k, sb.k) and sa.time == sb.time
    with pytest.raises(ValueError, match="shape"):
        FlowModel(Grid(length_x=0.2, nx=2, depth=DEPTH, ny=16), config).load_state_dict(saved)


def test_state_is_read_only():
    model = FlowModel(Grid(length_x=0.2, nx=1, depth=DEPTH, ny=8), FlowConfig(slope=0.03, depth=DEPTH))
    with pytest.raises(ValueError):
        model.state.U[0, 0] = 1.0
    assert isinstance(model.state, FlowState)


def test_steady_2d_mean_momentum_balance():
    # Periodic x: pressure, advection and x-diffusion fluxes cancel in the
    # domain sum, so at steady state the x-mean wall stress equals the driving
    # plus the x-mean integrated source (0.5 % asked; measured 4e-6).
    grid = Grid(length_x=0.2, nx=8, depth=DEPTH, ny=24)
    config = FlowConfig(slope=0.03, depth=DEPTH)
    x, y = grid.x_centres[None, :], grid.y_centres[:, None]
    band = y < 0.2 * DEPTH
    F = np.where(band, -300.0 * np.sin(2 * np.pi * x / grid.length_x) - 100.0, 0.0)
    z = np.zeros_like(F)
    state = FlowModel(grid, config).solve_steady(Sources(F_x=F, F_y=z, S_k=z, C=z), tol=1e-6,
                                                 max_steps=20000)
    from cfd.diagnostics import bed_shear_velocity

    u_star = bed_shear_velocity(grid, state.U, config)
    wall = np.mean(u_star * np.abs(u_star))
    F_faces = 0.5 * (F + np.roll(F, 1, axis=1))  # the solver applies F on the x-faces
    drive = config.gravity * DEPTH * config.slope + np.sum(F_faces.mean(axis=1) / config.density * grid.dy)
    assert wall == pytest.approx(drive, rel=0.005)
    assert np.max(np.abs(divergence(grid, state.U, state.V))) < 1e-10 * np.max(state.U) / grid.dx


def test_near_wall_face_operators_are_exact_on_log_layer():
    from cfd.operators import log_mean, power_law_gradient_weight

    # log mean of a diffusivity linear in y gives the exact flux: with
    # nu_t = kappa u* y and stress u*^2, the jump is (u*/kappa) ln(y_b/y_a).
    ya, yb, kappa, us = 0.5e-3, 1.5e-3, 0.41, 0.1
    D = log_mean(np.array([kappa * us * ya]), np.array([kappa * us * yb]))
    jump = us**2 * (yb - ya) / D
    assert jump[0] == pytest.approx(us / kappa * np.log(yb / ya), rel=1e-12)
    # the power-law face gradient of eps = A/y is exact: -A/y_f^2
    y = np.array([[0.5e-3], [1.5e-3], [2.5e-3]])
    yf = np.array([[1.0e-3], [2.0e-3]])
    eps = 2.0 / y
    w = power_law_gradient_weight(y, yf, eps)
    grad = w * np.diff(eps, axis=0) / np.diff(y, axis=0)
    assert np.allclose(grad, -2.0 / yf**2, rtol=1e-12)
    assert np.allclose(power_law_gradient_weight(y, yf, np.full_like(y, 3.0)), 1.0, atol=0.1)
