"""Clear-water checks of the 1DV k-epsilon model against the rough-bed log law.

Case S1 of DESIGN section 7 without sediment: i_b = 0.03, h = 0.0385 m,
k_s = 0.005 m, u* = sqrt(g h i_b) = 0.1064 m/s. Default grid: ny = 32 uniform
cells, first cell centre y_1 = 0.60 mm above the bed (> k_s/30 = 0.17 mm).

Measured model figures (ny = 32; the depth mean takes the wall function's log
law in the wall cell, as the log-law mean does): U_m is 4.7 % (damped lid) /
3.9 % (symmetry) above the log-law mean; the U profile is within 2.2 % of the
log law below 0.2 h. The excess is the standard k-epsilon model's wake:
an independent continuous solution of the same 1DV equations (scipy
solve_bvp, test_agrees_with_continuous_model) gives U_m +4.8 % (damped) /
+3.95 % (symmetry) at the same y_1 (+4.4 to +4.8 % for y_1 = 0.3-1.2 mm), and
the finite-volume profile is within 0.13 % of it. On uniform grids
ny = 16-64 the finite-volume U_m is 0.07-0.16 points below the continuous
model at the same y_1 (the unrefined link between y_1 and the second
centre); this needs P_k at the cell centre from the stresses and the eps
sources as cell means (test_k_and_eps_sources_are_exact_in_a_log_layer):
without them the second cell has k 18 % and eps 32 % high at every ny, and
U_m drifts from -0.5 to +1.0 points off the continuous model for
ny = 16-64. In the outer flow the model's nu_t is 15-18 % below
kappa u* y (1 - y/h); near the bed its local slope tends to the model's own
kappa, kappa^2 = (C2 - C1) sigma_eps sqrt(C_mu), kappa = 0.433, as it must.
"""

import math

import numpy as np
import pytest

from cfd import diagnostics
from cfd.config import FlowConfig
from cfd.grid import Grid
from cfd.kepsilon import eddy_viscosity, strain_rate_squared
from cfd.operators import log_mean
from cfd.solver import FlowModel
from cfd.state import FlowState

SLOPE, DEPTH, KS = 0.03, 0.0385, 0.005


def steady(ny=32, surface="damped", stretching=1.0):
    grid = Grid(length_x=10 * DEPTH, nx=1, depth=DEPTH, ny=ny, stretching=stretching)
    config = FlowConfig(slope=SLOPE, depth=DEPTH, roughness=KS, surface=surface)
    state = FlowModel(grid, config).solve_steady(tol=1e-9)
    return grid, config, state


@pytest.fixture(scope="module")
def damped():
    return steady(surface="damped")


@pytest.fixture(scope="module")
def symmetric():
    return steady(surface="symmetry")


def mean_ratio(grid, config, state):
    # the wall cell counts with the log law of the wall function, as in the formula
    u_star = config.shear_velocity
    return (diagnostics.depth_mean_velocity(grid, state.U, config)
            / diagnostics.log_law_depth_mean(u_star, DEPTH, KS))


def test_bed_shear_velocity_is_sqrt_ghi(damped):
    # Steady momentum balance: tau_w/rho = g h i_b exactly in the discrete model.
    grid, config, state = damped
    u_star = diagnostics.bed_shear_velocity(grid, state.U, config)
    assert u_star[0] == pytest.approx(config.shear_velocity, rel=1e-6)


@pytest.mark.parametrize("surface", ["damped", "symmetry"])
def test_depth_mean_velocity_near_log_law(surface, damped, symmetric):
    # Measured +4.7 % (damped) / +3.9 % (symmetry); 6 % bounds both and fails
    # for a wrong wall function or closure (the paper's misprinted C2/C3 swap,
    # or linear face interpolation near the wall, gives +7 % and more).
    grid, config, state = damped if surface == "damped" else symmetric
    ratio = mean_ratio(grid, config, state)
    assert 1.0 < ratio < 1.06


def test_depth_mean_velocity_within_five_percent_with_symmetry_lid(symmetric):
    # The brief's 5 %: met with the symmetry lid (+3.9 %).
    assert abs(mean_ratio(*symmetric) - 1.0) < 0.05


def test_depth_mean_velocity_within_five_percent_with_damped_lid(damped):
    # Measured +4.7 %; the continuous k-epsilon model gives +4.8 % at this y_1
    # (+4.4 to +4.8 % for y_1 = 0.3-1.2 mm): the margin is the model's, not the grid's.
    assert abs(mean_ratio(*damped) - 1.0) < 0.05


def test_log_law_below_fifth_of_depth(damped):
    # 3 % asked; measured 2.2 % (continuous model 2.3 %). The first cell is on the log law by
    # construction of the wall function (checked to 1e-6).
    grid, config, state = damped
    y = grid.y_centres
    dev = state.U[:, 0] / diagnostics.log_law_velocity(y, config.shear_velocity, KS) - 1.0
    assert abs(dev[0]) < 1e-6
    assert np.max(np.abs(dev[y < 0.2 * DEPTH])) < 0.03
    wake = np.max(dev[y >= 0.2 * DEPTH])
    print(f"wake (max U/U_log - 1 above 0.2 h): {wake:.3f}")
    assert 0.0 < wake < 0.08


def continuous_solution(y1, surface):
    """The steady 1DV k-epsilon equations solved as an ODE boundary-value problem.

    tau = u*^2 (1 - y/h) = (nu + nu_t) dU/dy closes the momentum equation; k and
    eps obey their steady equations on [y_1, h] with the wall-function values
    at y_1 and the lid conditions at h. Independent of the finite volumes.
    """
    from scipy.integrate import cumulative_trapezoid, solve_bvp

    config = FlowConfig(slope=SLOPE, depth=DEPTH, roughness=KS, surface=surface)
    c, nu, h = config.constants, config.viscosity, DEPTH
    us = config.shear_velocity

    def rhs(y, Y):
        k, qk, e, qe = np.maximum(Y[0], 1e-12), Y[1], np.maximum(Y[2], 1e-12), Y[3]
        nut = c.C_mu * k * k / e
        P = nut * (us**2 * (1 - y / h) / (nu + nut)) ** 2
        return np.vstack([qk / (nu + nut / c.sigma_k), e - P,
                          qe / (nu + nut / c.sigma_eps), -(e / k) * (c.C1 * P - c.C2 * e)])

    def bc(a, b):
        top = b[3] if surface == "symmetry" else \
            b[2] - c.C_mu**0.75 * max(b[0], 1e-12) ** 1.5 / (c.kappa * 0.07 * h)
        return np.array([a[0] - us**2 / np.sqrt(c.C_mu), a[2] - us**3 / (c.kappa * y1), b[1], top])

    y = np.linspace(y1, h, 400)
    guess = np.vstack([us**2 / np.sqrt(c.C_mu) * (1 - y / h) + 0.3 * us**2, 0 * y,
                       us**3 / (c.kappa * y) * (1 - y / h) + 0.5 * us**3 / h, 0 * y])
    sol = solve_bvp(rhs, bc, y, guess, tol=1e-6, max_nodes=100000)
    assert sol.status == 0
    yy = np.linspace(y1, h, 8000)
    k, _, e, _ = sol.sol(yy)
    nut = c.C_mu * k * k / e
    U = us / c.kappa * np.log(30 * y1 / KS) + cumulative_trapezoid(
        us**2 * (1 - yy / h) / (nu + nut), yy, initial=0.0)
    return yy, U


@pytest.mark.parametrize("surface", ["damped", "symmetry"])
def test_agrees_with_continuous_model(surface, damped, symmetric):
    grid, config, state = damped if surface == "damped" else symmetric
    y, U_exact = continuous_solution(grid.y_centres[0], surface)
    yc = grid.y_centres
    ratio = state.U[:, 0] / np.interp(yc, y, U_exact)
    # Measured 0.13 % (0.12 % above 0.2 h). Without P_k at the cell centre
    # and the cell-mean eps sources: 1.4 % (second cell), 0.65 % above 0.2 h.
    assert np.max(np.abs(ratio - 1.0)) < 0.005
    assert np.max(np.abs(ratio[yc > 0.2 * DEPTH] - 1.0)) < 0.003


def test_reynolds_stress_linear_and_momentum_balance(damped):
    grid, config, state = damped
    nu_t = eddy_viscosity(state.k, state.eps, config.constants)
    rs = diagnostics.reynolds_stress(grid, state.U, nu_t, config.viscosity)[:, 0]
    total = rs + diagnostics.viscous_stress(grid, state.U, config.viscosity)[:, 0]
    y = grid.y_faces[1:-1]
    expected = config.shear_velocity**2 * (1.0 - y / DEPTH)
    band = (y >= 0.1 * DEPTH) & (y <= 0.9 * DEPTH)
    # -<uv> alone: the viscous part is < 1 % of the total in the band (5 % asked).
    assert np.max(np.abs(rs[band] / expected[band] - 1.0)) < 0.05
    # Total stress closes the steady momentum balance (0.5 % asked; the
    # discrete balance is exact up to the steady tolerance).
    assert np.max(np.abs(total / expected - 1.0)) < 0.005


def test_k_decreases_upward_and_surface_damping(damped, symmetric):
    _, config, s_d = damped
    _, _, s_s = symmetric
    k_d, k_s = s_d.k[:, 0], s_s.k[:, 0]
    # Above the wall cells k decreases monotonically upward (Nezu: exp(-2y/h)).
    assert np.all(np.diff(k_d[2:]) < 0.0)
    # Damping raises eps at the lid, so k and nu_t fall there: the damped
    # surface k is clearly (> 20 %) below the symmetric one; deep in the flow
    # the two agree to 1 %.
    assert k_d[-1] < 0.8 * k_s[-1]
    assert k_d[5] == pytest.approx(k_s[5], rel=0.01)
    nu_d = eddy_viscosity(s_d.k, s_d.eps, config.constants)[-1, 0]
    nu_s = eddy_viscosity(s_s.k, s_s.eps, config.constants)[-1, 0]
    assert nu_d < 0.5 * nu_s
    # With symmetry k is flat at the lid (zero gradient), with damping it is not.
    assert abs(k_s[-1] - k_s[-2]) < 0.5 * abs(k_d[-1] - k_d[-2])


def test_grid_independence():
    # Doubling ny (32 -> 64 uniform; y_1 0.60 -> 0.30 mm) changes U_m < 1 %
    # (measured -0.48 %; the continuous model itself changes by -0.33 % with y_1).
    grid, config, coarse = steady(ny=32)
    grid2, _, fine = steady(ny=64)
    um1 = diagnostics.depth_mean_velocity(grid, coarse.U)
    um2 = diagnostics.depth_mean_velocity(grid2, fine.U)
    assert abs(um2 / um1 - 1.0) < 0.01


def test_kappa_diagnostic_is_one_on_exact_log_law():
    grid = Grid(length_x=1.0, nx=1, depth=DEPTH, ny=32)
    u_star = 0.1
    U = diagnostics.log_law_velocity(grid.y_centres, u_star, KS)[:, None]
    d = diagnostics.kappa_diagnostic(grid, U, u_star)[:, 0]
    # Centre-difference of a logarithm on a uniform grid: error
    # ~ (dy/y)^2/12, < 1 % above the third face.
    assert np.allclose(d[3:], 1.0, rtol=0.01)
    # A log layer of slope 1/0.3 gives 0.41/0.3.
    d3 = diagnostics.kappa_diagnostic(grid, U * 0.41 / 0.3, u_star)[:, 0]
    assert np.allclose(d3[3:], 0.41 / 0.3, rtol=0.01)


def test_clearwater_json():
    from cfd.clearwater import clearwater_json

    out = clearwater_json(SLOPE, DEPTH, KS, nx=1, ny=24)
    assert out["u_star"] == pytest.approx(math.sqrt(9.81 * DEPTH * SLOPE), rel=1e-5)
    prof = out["profile"]
    assert set(prof) == {"y", "U", "k", "eps", "nu_t", "reynolds_stress"}
    assert all(len(v) == 24 for v in prof.values())
    assert 1.0 < out["U_mean"] / out["U_mean_log_law"] < 1.08


@pytest.mark.parametrize("stretching", [1.0, 1.2])
def test_eps_diffusion_is_exact_in_a_log_layer_on_stretched_grids(stretching):
    """In a log layer (k uniform, eps = u*^3/(kappa y), nu_t = C_mu k^2/eps linear in y)
    the discrete eps diffusion d/dy((nu + nu_t/sigma_eps) d eps/dy) of every interior cell
    equals the exact flux difference over the cell. The power-law face gradient is exact
    for eps ~ 1/y; the diffusivity must then be the face value, which the plain average of
    the two cells is only midway between their centres (on a stretched grid the eps
    diffusion is then 6 % off next to the wall, and a wall cell with thinner cells above starves the eps flux). Measured
    error: the O(dt) of one implicit step, 3e-5; without the face
    interpolation it is 6 % on the stretched grid."""
    grid = Grid(length_x=1.0, nx=1, depth=DEPTH, ny=16, stretching=stretching)
    config = FlowConfig(slope=SLOPE, depth=DEPTH, roughness=KS)
    model = FlowModel(grid, config)
    c = config.constants
    us, kappa = config.shear_velocity, c.kappa
    y = grid.y_centres[:, None]
    k = np.full_like(y, us**2 / np.sqrt(c.C_mu))
    eps = us**3 / (kappa * y)
    nu_t = eddy_viscosity(k, eps, c)
    dt = 1e-8
    zero = np.zeros_like(eps)
    new = model._scalar_step(eps, nu_t, c.sigma_eps, zero, zero, dt, zero, np.zeros((grid.ny + 1, 1)),
                             bottom_value=eps[0], top_value=None, power_law=True)
    rate = (new - eps)[:, 0] / dt
    yf = grid.y_faces[1:-1]  # interior faces
    flux = -(config.viscosity + c.C_mu * k[0, 0] ** 2 * kappa * yf / us**3 / c.sigma_eps) * us**3 / (kappa * yf**2)
    exact = (flux[1:] - flux[:-1]) / grid.dy[1:-1]
    np.testing.assert_allclose(rate[1:-1], exact, rtol=1e-4)


@pytest.mark.parametrize("stretching", [1.0, 1.2])
def test_k_and_eps_sources_are_exact_in_a_log_layer(stretching):
    """In a log layer (U = (u*/kappa) ln(30 y/k_s), k uniform, eps = u*^3/(kappa y)) one
    step of the solver changes k and eps at the rates of the continuous equations,
    averaged over each cell: k not at all (no diffusion, P_k = eps at every height), eps
    by the exact diffusion flux difference plus the cell mean of
    (eps/k)(C_1eps - C_2eps) eps ~ 1/y^2. This needs P_k from the shear rate at the cell
    centre (the mean of the squared corner rates puts it 65 % high in the second cell of
    a uniform grid) and the eps sources as cell means (their centre values are 1/9 short
    in the second cell of a uniform grid, against the cell-mean diffusion). Viscosity
    negligible (1e-12 m2/s), so that the log layer is the wall function's own; wall and
    lid cells excluded (Dirichlet, and tau = 0 at the lid; symmetry lid, so that
    the lid value of the damped lid does not leak into the rates). Measured error: the O(dt) of
    one implicit step, < 1e-5 of eps for k and of the source for eps."""
    grid = Grid(length_x=1.0, nx=1, depth=DEPTH, ny=16, stretching=stretching)
    config = FlowConfig(slope=SLOPE, depth=DEPTH, roughness=KS, viscosity=1e-12, surface="symmetry")
    c = config.constants
    us, kappa = config.shear_velocity, c.kappa
    y = grid.y_centres[:, None]
    k = np.full_like(y, us**2 / np.sqrt(c.C_mu))
    eps = us**3 / (kappa * y)
    U = diagnostics.log_law_velocity(y, us, KS)
    state = FlowState(U=U, V=np.zeros((grid.ny + 1, 1)), k=k, eps=eps, P=np.zeros_like(U), time=0.0)
    dt = 1e-8
    new = FlowModel(grid, config, state).advance(dt)
    inner = slice(1, -1)
    rate_k = (new.k - k)[inner, 0] / dt
    assert np.max(np.abs(rate_k) / eps[inner, 0]) < 1e-4
    rate_eps = (new.eps - eps)[inner, 0] / dt
    ys, yn = grid.y_faces[1:-2], grid.y_faces[2:-1]  # lower and upper faces of the inner cells

    def flux(yf):
        return -(config.viscosity + kappa * us * yf / c.sigma_eps) * us**3 / (kappa * yf**2)

    diffusion = (flux(yn) - flux(ys)) / (yn - ys)
    source = -(c.C2 - c.C1) * np.sqrt(c.C_mu) * us**4 / (kappa**2 * ys * yn)
    err = np.abs(rate_eps - diffusion - source) / np.abs(source)
    assert np.max(err) < 1e-4


def test_centre_shear_rate_is_exact_for_a_linear_stress():
    """Steady uniform flow has the stress u*^2 (1 - y/h) whatever the diffusivity. With U
    from that stress through the momentum equation's face diffusivity (log mean), the
    shear rate of P_k at every cell centre is the stress there over the cell's
    diffusivity, for any positive diffusivity profile, on a stretched grid too, and in
    the wall and lid cells."""
    grid = Grid(length_x=1.0, nx=1, depth=DEPTH, ny=16, stretching=1.2)
    rng = np.random.default_rng(3)
    gamma = 1e-6 + 1e-4 * rng.uniform(0.2, 1.0, (grid.ny, 1))
    us = 0.1
    tau = us**2 * (1.0 - grid.y_faces / DEPTH)
    jumps = tau[1:-1] * np.diff(grid.y_centres) / log_mean(gamma[:-1, 0], gamma[1:, 0])
    U = (1.0 + np.concatenate([[0.0], np.cumsum(jumps)]))[:, None]
    s2 = strain_rate_squared(grid, U, np.zeros((grid.ny + 1, 1)), gamma, np.array([us**2]))
    exact = (us**2 * (1.0 - grid.y_centres / DEPTH) / gamma[:, 0]) ** 2
    np.testing.assert_allclose(s2[:, 0], exact, rtol=1e-12)


@pytest.mark.parametrize("loops", ["compiled", "numpy"])
def test_a_flow_state_owns_read_only_arrays_and_refuses_bad_fields(loops, monkeypatch):
    """A state's arrays are read-only and its own: a copy of what it was given, or (``adopt``)
    the C-contiguous float arrays that own their data, such as an earlier state's. The checks
    of the fields (finite, k and eps > 0) refuse a bad field, adopted or not, with either set
    of loops (the compiled check, ``cfd.native.state_pass``, and numpy's)."""
    from cfd import native

    if loops == "compiled" and not native.available:
        pytest.skip("the compiled loops are not built")
    monkeypatch.setattr(native, "enabled", loops == "compiled")
    ny = 4
    U, k, eps = np.full((ny, 1), 0.3), np.full((ny, 1), 1e-4), np.full((ny, 1), 1e-3)
    V, P = np.zeros((ny + 1, 1)), np.zeros((ny, 1))
    copied = FlowState(U=U, V=V, k=k, eps=eps, P=P)
    assert copied.U is not U and not copied.U.flags.writeable
    U[0, 0] = 9.0  # the caller's array changes, the state does not
    assert copied.U[0, 0] == 0.3
    view = np.full((ny, 2), 1e-4)[:, :1]  # does not own its data: copied even when adopting
    fortran = np.asfortranarray(np.full((ny, 2), 0.3))[:, :1].copy(order="F")  # owns, not C-contiguous
    adopted = FlowState(U=U, V=V, k=view, eps=eps, P=P, adopt=True)
    assert adopted.U is U and not U.flags.writeable and adopted.k is not view
    assert FlowState(U=fortran, V=V, k=k, eps=eps, P=P, adopt=True).U.flags.c_contiguous
    with pytest.raises(ValueError, match="read-only"):
        U[0, 0] = 1.0
    later = FlowState(U=copied.U, V=copied.V, k=copied.k, eps=copied.eps, P=copied.P, time=1.0, adopt=True)
    assert all(getattr(later, f) is getattr(copied, f) for f in ("U", "V", "k", "eps", "P"))
    for name, bad, message in [("U", np.nan, "FlowState.U holds non-finite"), ("V", np.inf, "FlowState.V holds"),
                               ("P", -np.inf, "FlowState.P holds"), ("k", np.nan, "FlowState.k holds"),
                               ("eps", 0.0, "> 0"), ("k", -1e-9, "> 0")]:
        fields = {"U": np.full((ny, 1), 0.3), "V": np.zeros((ny + 1, 1)), "k": np.full((ny, 1), 1e-4),
                  "eps": np.full((ny, 1), 1e-3), "P": np.zeros((ny, 1))}
        fields[name][-1, 0] = bad
        for adopt in (False, True):
            with pytest.raises(ValueError, match=message):
                FlowState(**fields, adopt=adopt)
