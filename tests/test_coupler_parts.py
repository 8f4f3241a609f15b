"""Unit tests of the coupler's parts, without the engine (issue 13, point 5).

Every expected value is computed here, from the formula written out, a closed form or a
small model of the integrator, not by the function under test. Tolerances: round-off of a
few floating-point operations (1e-12 relative or tighter) unless stated otherwise.
"""

from __future__ import annotations

import math
import sys
import threading

import numpy as np
import pytest

from cfd.grid import Grid
from cfd.state import AppliedExchange

from coupling.config.settings import ParticleConfig
from coupling.coupler.budget import ColumnBudget
from coupling.coupler.grains import GrainCount, NonDragForces, implicit_drag, interval_impulse
from coupling.coupler.overlap import OverlapWorker, switch_interval
from coupling.coupler.sources import Exchange, ExchangeRecord, SourceAverage, x_average
from coupling.coupler.timing import Timings
from coupling.engine.bed import FluidFacts

ROUND_OFF = 1e-12


# -- implicit drag -------------------------------------------------------------------------------
def _implicit_by_hand(F, u, m, G, dt):
    """F = (F_exp - (dt/tau) G) / (1 + dt/tau), dt/tau = dt |F_exp| / (m |u_r|), component by component."""
    F_norm = math.sqrt(sum(c * c for c in F))
    u_norm = math.sqrt(sum(c * c for c in u))
    r = dt * F_norm / (m * u_norm) if u_norm > 0.0 else 0.0
    return [(F[i] - r * G[i]) / (1.0 + r) for i in range(3)]


def test_implicit_drag_equals_the_formula_for_hand_picked_grains():
    grains = [  # F_exp [N], u_r [m/s], m [kg], G [N]
        ((2.0e-3, -1.0e-3, 5.0e-4), (0.30, -0.10, 0.05), 1.7e-4, (4.0e-4, -1.2e-3, 0.0)),
        ((-3.0e-4, 6.0e-4, 0.0), (-0.02, 0.04, 0.0), 2.0e-4, (1.0e-4, -1.5e-3, 2.0e-5)),
        ((5.0e-2, 0.0, 0.0), (1.5, 0.0, 0.0), 1.0e-5, (0.0, -1.0e-4, 0.0)),  # dt/tau ~ 3: a dense case
        ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1.7e-4, (3.0e-4, -1.2e-3, 0.0)),  # at rest in the fluid
    ]
    dt = 1.0e-3
    F, u, m, G = (np.array([g[i] for g in grains], dtype=float) for i in range(4))
    got = implicit_drag(F, u, m, G, dt)
    expected = np.array([_implicit_by_hand(*g, dt) for g in grains])
    assert got.shape == (4, 3)
    np.testing.assert_allclose(got, expected, rtol=ROUND_OFF, atol=1e-18)
    # the third grain: dt/tau = 1e-3 * 0.05 / (1e-5 * 1.5) = 10/3, so F_x = (0.05 - 0)/(1 + 10/3)
    assert got[2, 0] == pytest.approx(0.05 / (1.0 + 10.0 / 3.0), rel=ROUND_OFF)


@pytest.mark.parametrize("dt", [1e-5, 1e-3, 1e-1, 10.0])
def test_implicit_drag_keeps_a_grain_at_terminal_velocity(dt):
    """F_exp = -G (the drag balances the other forces): the implicit drag is -G for any dt."""
    G = np.array([[0.0, -2.3e-3, 0.0], [1.0e-4, -1.2e-3, 3.0e-5]])
    u = np.array([[0.0, 0.51, 0.0], [-0.05, 0.3, -0.01]])
    m = np.array([1.0e-4, 2.5e-4])
    got = implicit_drag(-G, u, m, G, dt)
    np.testing.assert_allclose(got, -G, rtol=ROUND_OFF, atol=1e-20)


def test_implicit_drag_tends_to_the_explicit_one_with_a_first_order_error():
    """For dt << tau, F_impl - F_exp = -(dt/tau)(F_exp + G) + O((dt/tau)^2): the first-order
    term of 1/(1 + r) = 1 - r + r^2 - ...; the remainder r^2/(1 + r)|F_exp + G| is below r^2|F_exp + G|."""
    F = np.array([[2.0e-3, -1.0e-3, 5.0e-4]])
    u = np.array([[0.30, -0.10, 0.05]])
    G = np.array([[4.0e-4, -1.2e-3, 0.0]])
    tau = 0.1  # [s]: the mass that gives it, m = tau |F| / |u|
    m = np.array([tau * np.linalg.norm(F) / np.linalg.norm(u)])
    differences = []
    for dt in (1e-3, 1e-4, 1e-5, 1e-6):
        r = dt / tau
        difference = implicit_drag(F, u, m, G, dt) - F
        predicted = -r * (F + G)
        assert np.max(np.abs(difference - predicted)) <= r * r * np.max(np.abs(F + G)) * (1 + 1e-6)
        differences.append(np.max(np.abs(difference)))
    orders = np.log10(np.array(differences[:-1]) / np.array(differences[1:]))
    assert orders == pytest.approx(1.0, abs=0.01)  # observed order of the error in dt


def test_implicit_drag_is_bounded_where_dt_over_tau_is_large():
    """F_impl = F_exp/(1 + r) + (-G) r/(1 + r): a convex combination of F_exp and -G, so each
    component lies between them for any r, and tends to -G as r grows (no overshoot, unlike an
    explicit drag held for the interval)."""
    F = np.array([[4.0e-2, -1.0e-2, 2.0e-3]])
    u = np.array([[0.8, -0.2, 0.04]])
    G = np.array([[1.0e-4, -1.5e-3, 0.0]])
    m = np.array([1.0e-4])
    tau = m[0] * np.linalg.norm(u) / np.linalg.norm(F)
    low, high = np.minimum(F, -G), np.maximum(F, -G)
    for ratio in (1e-2, 1.0, 1e2, 1e4, 1e6):
        got = implicit_drag(F, u, m, G, ratio * tau)
        assert np.all(got >= low - 1e-15) and np.all(got <= high + 1e-15), (ratio, got)
    far = implicit_drag(F, u, m, G, 1e6 * tau)
    assert np.max(np.abs(far + G)) <= 1.01e-6 * np.max(np.abs(F + G))  # (F + G)/(1 + r)


# -- the impulse of an interval under velocity Verlet ----------------------------------------------
def _verlet_drag_impulse(previous, now, steps, dt, setup):
    """The drag impulse over ``steps`` velocity-Verlet steps, counted half-kick by half-kick: the
    first half-kick uses the force of the last force computation (the previous drag, unless a
    setup recomputed it), every force computation after a drift reads the hook's new drag."""
    stored = now if setup else previous
    impulse = np.zeros_like(now)
    for _ in range(steps):
        impulse = impulse + 0.5 * dt * stored
        stored = now
        impulse = impulse + 0.5 * dt * stored
    return impulse


@pytest.mark.parametrize("setup", [False, True])
def test_interval_impulse_is_what_velocity_verlet_gives(setup):
    previous = np.array([[1.0e-3, -2.0e-3, 0.0], [5.0e-4, 0.0, 1.0e-4]])
    now = np.array([[1.5e-3, -1.0e-3, 2.0e-4], [-5.0e-4, 3.0e-4, 0.0]])
    steps, dt = 50, 2.0e-5
    expected = _verlet_drag_impulse(previous, now, steps, dt, setup)
    np.testing.assert_allclose(interval_impulse(now, previous, steps, dt, setup), expected, rtol=1e-12)


# -- non-drag forces ---------------------------------------------------------------------------------
def _dem_gravity(g, sigma, rho, added_mass, sin_theta, streamwise):
    """DESIGN 4.1: the DEM spheres carry sigma + C_M rho; per unit of that mass the weight is
    g sigma sin theta / (sigma + C_M rho) along the slope (no buoyancy along x in uniform flow)
    and g (sigma - rho) cos theta / (sigma + C_M rho) across it; without the streamwise
    component, the bed-normal part alone."""
    inertial = sigma + added_mass * rho
    cos_theta = math.sqrt(1.0 - sin_theta ** 2)
    return np.array([g * sigma * sin_theta / inertial if streamwise else 0.0,
                     -g * (sigma - rho) * cos_theta / inertial, 0.0])


@pytest.mark.parametrize("streamwise", [True, False])
def test_non_drag_force_is_the_momentum_balance_and_new_grains_get_their_weight(streamwise):
    sigma, rho, c_m, g, sin_theta = 2650.0, 1000.0, 0.5, 9.81, 0.05
    particles = ParticleConfig(density=sigma, added_mass=c_m, streamwise_gravity=streamwise)
    estimate = NonDragForces.in_dem(particles, FluidFacts(slope=sin_theta, depth=0.04, density=rho, gravity=g))
    weight_per_mass = _dem_gravity(g, sigma, rho, c_m, sin_theta, streamwise)
    dt = 1.0e-3
    mass = np.array([1.7e-4, 2.1e-4, 1.9e-4])

    # interval 1: grains 7, 3, 120 seen for the first time (120 makes the tables grow)
    ids = np.array([7, 3, 120])
    v1 = np.array([[0.10, 0.02, 0.0], [0.30, -0.05, 0.01], [0.0, 0.0, 0.0]])
    drag1 = np.array([[1e-4, 2e-4, 0.0], [3e-4, -1e-4, 0.0], [0.0, 1e-4, 0.0]])
    first = estimate.estimate(ids, v1, mass, drag1, interval_index=1, interval=dt)
    np.testing.assert_allclose(first, mass[:, None] * weight_per_mass[None, :], rtol=ROUND_OFF, atol=0.0)

    # interval 2: 3 and 120 again (in another order), 7 gone, 55 new
    ids2 = np.array([120, 55, 3])
    v2 = np.array([[0.05, 0.01, 0.002], [0.2, 0.0, 0.0], [0.32, -0.08, 0.0]])
    m2 = np.array([mass[2], 2.0e-4, mass[1]])
    drag2 = np.array([[2e-4, 5e-5, 0.0], [1e-4, 1e-4, 0.0], [2.5e-4, -2e-4, 1e-5]])
    second = estimate.estimate(ids2, v2, m2, drag2, interval_index=2, interval=dt)
    before = {7: v1[0], 3: v1[1], 120: v1[2]}
    expected = np.array([m2[0] * (v2[0] - before[120]) / dt - drag2[0],
                         m2[1] * weight_per_mass,
                         m2[2] * (v2[2] - before[3]) / dt - drag2[2]])
    np.testing.assert_allclose(second, expected, rtol=1e-12, atol=1e-18)

    # interval 4: grain 7 was last seen in interval 1, not 3: it counts as new
    again = estimate.estimate(np.array([7]), np.array([[0.1, 0.0, 0.0]]), mass[:1], np.zeros((1, 3)),
                              interval_index=4, interval=dt)
    np.testing.assert_allclose(again, mass[:1, None] * weight_per_mass[None, :], rtol=ROUND_OFF, atol=0.0)


def test_a_grain_no_contact_acts_on_expects_its_weight_not_the_last_intervals_collision():
    """With the engine's force of the interval's last step given, a grain on which that force
    is its drag plus its weight (to round-off) expects its weight over the next interval, even
    when its momentum balance over the last one says a collision acted (the rebound is over);
    a grain with a contact force on it keeps the momentum balance; without the force, as
    before. Weights written out here (``_dem_gravity``); mass and velocities made up."""
    particles = ParticleConfig()
    facts = FluidFacts(slope=0.03, depth=0.04)
    estimate = NonDragForces.in_dem(particles, facts)
    g = _dem_gravity(9.81, particles.density, 1000.0, particles.added_mass, 0.03, True)
    dt = 1.0e-3
    ids = np.array([4, 9, 12])
    mass = np.array([2.0e-4, 2.1e-4, 1.9e-4])
    estimate.estimate(ids, np.array([[0.5, -0.2, 0.0]] * 3), mass, np.zeros((3, 3)), interval_index=1, interval=dt)
    # interval 1 -> 2: each grain rebounded (v -0.2 -> +0.2); 4 and 12 are free of contacts
    # at its end, 9 still touches the bed with a contact force of 3e-4 N along y
    v2 = np.array([[0.4, 0.2, 0.0]] * 3)
    drag = np.array([[1e-4, -2e-5, 0.0], [2e-4, 1e-5, 3e-6], [-1e-4, 0.0, 0.0]])
    weight = mass[:, None] * g[None, :]
    force = drag + weight
    force[1, 1] += 3.0e-4
    got = estimate.estimate(ids, v2, mass, drag, interval_index=2, interval=dt, force=force)
    balance = (v2 - np.array([0.5, -0.2, 0.0])) * (mass / dt)[:, None] - drag
    np.testing.assert_allclose(got[[0, 2]], weight[[0, 2]], rtol=ROUND_OFF, atol=0.0)
    np.testing.assert_allclose(got[1], balance[1], rtol=1e-12)
    assert got[0, 1] < 0.0 < balance[0, 1]  # the collision's upward impulse left out
    # a contact as small as 1e-6 of the weight still counts as one (round-off is 1e-16)
    again = NonDragForces.in_dem(particles, facts)
    again.estimate(ids[:1], np.array([[0.5, -0.2, 0.0]]), mass[:1], np.zeros((1, 3)), interval_index=1, interval=dt)
    touching = weight[:1] + drag[:1] + np.array([[0.0, 1e-6 * abs(weight[0, 1]), 0.0]])
    kept = again.estimate(ids[:1], v2[:1], mass[:1], drag[:1], interval_index=2, interval=dt, force=touching)
    np.testing.assert_allclose(kept, balance[:1], rtol=1e-12)


@pytest.mark.xfail(strict=True, reason="known defect kept for bit-identical results (issue 13 report): "
                   "the tables start at seen = -1, which is what 'seen in interval -1' means, so in the "
                   "run's very first interval (index 0) every grain counts as seen, with velocity 0 before")
def test_grains_of_the_first_interval_get_their_weight():
    particles = ParticleConfig()
    estimate = NonDragForces.in_dem(particles, FluidFacts(slope=0.03, depth=0.04))
    mass = np.array([2e-4])
    got = estimate.estimate(np.array([1]), np.zeros((1, 3)), mass, np.zeros((1, 3)), interval_index=0,
                            interval=1e-3)
    weight = mass[0] * _dem_gravity(9.81, particles.density, 1000.0, particles.added_mass, 0.03, True)
    np.testing.assert_allclose(got[0], weight, rtol=ROUND_OFF)


# -- source averaging ------------------------------------------------------------------------------
def _sequence(n, shape, seed=11):
    rng = np.random.default_rng(seed)
    force = rng.normal(size=(n,) + shape + (2,)) * 1e-3
    volume = rng.uniform(0.0, 1e-7, size=(n,) + shape)
    work = -rng.uniform(0.0, 1e-5, size=(n,) + shape)
    return force, volume, work


def _closed_form(X, n, a):
    """A_n = (1 - a)^(n-1) X_1 + sum_{k=2}^{n} a (1 - a)^(n-k) X_k (X_1 taken whole), n counted from 1."""
    total = (1.0 - a) ** (n - 1) * X[0]
    for k in range(2, n + 1):
        total = total + a * (1.0 - a) ** (n - k) * X[k - 1]
    return total


@pytest.mark.parametrize("window, interval", [(0.05, 1e-3), (0.0, 1e-3), (1e-4, 1e-3)])
def test_source_average_follows_the_exponential_recursion(window, interval):
    shape = (6, 3)
    n = 40
    _, volume, work = _sequence(n, shape)
    a = 1.0 if window <= 0.0 else min(1.0, interval / window)
    average = SourceAverage(shape, window, interval)
    for i in range(n):
        got_volume, got_work = average.update(volume[i], work[i])
        A_volume = _closed_form(volume, i + 1, a)
        A_work = _closed_form(work, i + 1, a)
        np.testing.assert_allclose(got_volume, A_volume, rtol=0, atol=ROUND_OFF * np.max(volume))
        np.testing.assert_allclose(got_work, A_work, rtol=0, atol=ROUND_OFF * np.max(np.abs(work)))


# -- momentum budget of the fluid column -----------------------------------------------------------
class _ColumnStandIn:
    """A fluid stand-in for the budget: a state with staggered U (ny, nx), V (ny + 1, nx), and a
    wall function u* = 0.05 U_1 (a made-up law: the budget only needs some u*(U_1))."""

    def __init__(self, U):
        self.set(U)

    def set(self, U):
        self.state = type("State", (), {"U": U, "V": np.zeros((U.shape[0] + 1, U.shape[1]))})()

    def wall_shear_velocity(self, U1):
        return 0.05 * U1


def test_column_budget_sums_the_terms_of_the_depth_integrated_momentum_equation():
    grid = Grid(length_x=0.1, nx=3, depth=0.04, ny=5, stretching=1.1)
    rho, g_s, dt = 1000.0, 0.29, 1e-3
    rng = np.random.default_rng(2)
    U = [rng.uniform(-0.5, 1.0, size=(5, 3)) for _ in range(6)]  # some reversed near the bed: the sign of u* counts
    f_x = [rng.normal(size=(5, 3)) for _ in range(5)]  # applied force on the fluid at the x-faces [N/m3]
    C = [rng.uniform(0.0, 0.3, size=(5, 3)) for _ in range(5)]
    flow = _ColumnStandIn(U[0])
    budget = ColumnBudget(grid, flow, g_s)
    assert budget.terms(0.0) is None
    budget.reset(time=2.0)
    zero = np.zeros((5, 3))
    for n in range(5):
        flow.set(U[n + 1])  # the fluid step
        applied = AppliedExchange(force_x=f_x[n], force_y=zero, U_drag=zero, V_drag=zero, dt=dt)
        budget.accumulate(applied, C[n], rho, 2.0 + n * dt)
    got = budget.terms(2.0 + 5 * dt)
    dy = grid.dy
    body, wall, particles = 0.0, 0.0, 0.0
    for n in range(5):
        alpha = 1.0 - C[n]
        body += g_s * sum(sum(alpha[j, i] for i in range(3)) / 3 * dy[j] for j in range(5))
        # the wall stress as the fluid step applies it at each x-face i: semi-implicit,
        # c U_1^new with c = u*^2/|U_1| of the old velocity (u* = 0.05 U_1 in the stand-in)
        wall += sum(0.5 * (alpha[0, i] + alpha[0, (i - 1) % 3])
                    * (0.05 * U[n][0, i]) ** 2 / abs(U[n][0, i]) * U[n + 1][0, i] for i in range(3)) / 3
        particles += sum(sum(f_x[n][j, i] / rho for i in range(3)) / 3 * dy[j] for j in range(5))
    body, wall, particles = body / 5, wall / 5, particles / 5
    # the tendency: the inertia int alpha dU dy of every step, with the alpha of that step at the
    # x-faces (the mean of the two cells beside each face, periodic)
    change = 0.0
    for n in range(5):
        alpha = 1.0 - C[n]
        for j in range(5):
            change += sum(0.5 * (alpha[j, i] + alpha[j, (i - 1) % 3]) * (U[n + 1][j, i] - U[n][j, i])
                          for i in range(3)) / 3 * dy[j]
    tendency = change / (5 * dt)
    assert got["intervals"] == 5
    assert got["body"] == pytest.approx(body, rel=ROUND_OFF)
    assert got["wall"] == pytest.approx(wall, rel=ROUND_OFF)
    assert got["particles"] == pytest.approx(particles, rel=ROUND_OFF)
    assert got["tendency"] == pytest.approx(tendency, rel=1e-9)  # a difference of two sums
    assert got["residual"] == pytest.approx((body - wall + particles - tendency) / body, rel=1e-9, abs=1e-12)
    assert got["steady_residual"] == pytest.approx((body - wall + particles) / body, rel=ROUND_OFF)


def test_column_budget_of_a_no_slip_column_in_a_deposit_closes_to_round_off():
    """The budget against the real fluid equation on an erodible bed's grid: a no-slip bottom
    below a frozen packing (C = 0.55 with a drag coefficient K below y = 0, clear water
    above), spun up from the clear-water start. What the budget sums must be what the fluid
    equation applied, so with the tendency its residual is round-off (nx = 1: no x-face
    interpolation of alpha); 1e-10 of the body force leaves the sums of 300 steps room. The
    no-slip wall's stress is small here but not zero: a budget without it (as on main before
    this test) is off by wall/body = 3.5e-3 and fails."""
    from cfd.config import FlowConfig
    from cfd.solver import FlowModel
    from cfd.state import Sources

    slope, depth, rho, dt = 0.035, 0.04, 1000.0, 1e-3
    grid = Grid(length_x=0.05, nx=1, depth=depth, ny=32, y_bottom=-0.012)
    flow = FlowModel(grid, FlowConfig(slope=slope, depth=depth, bed="no_slip"))
    deposit = (grid.y_centres < 0.0)[:, None]
    C = np.where(deposit, 0.55, 0.0)
    K = np.where(deposit, 2.0e4, 0.0)  # [kg m-3 s-1]: seepage alpha g i_b rho/K of about 8 mm/s
    zero = np.zeros_like(C)
    sources = Sources(F_x=zero, F_y=zero, S_k=zero, C=C, K=K)
    budget = ColumnBudget(grid, flow, 9.81 * slope)
    budget.reset(time=0.0)
    for n in range(300):
        _, applied = flow.advance_with_exchange(dt, sources)
        budget.accumulate(applied, C, rho, (n + 1) * dt)
    got = budget.terms(300 * dt)
    assert got["intervals"] == 300
    assert got["body"] == pytest.approx(9.81 * slope * float(np.sum((1.0 - C[:, 0]) * grid.dy)), rel=ROUND_OFF)
    assert got["wall"] > 1e-5 * got["body"], got  # the no-slip wall carries some of the load
    assert abs(got["residual"]) <= 1e-10, got


# -- grain count ---------------------------------------------------------------------------------------
def test_grain_count_counts_the_grains_that_left():
    count = GrainCount()
    assert count.observe(10, 0.0) == 0  # the first look sets the expectation
    count.changed(5)   # 5 created
    assert count.observe(15, 0.001) == 0
    assert count.observe(12, 0.002) == 3
    count.changed(-2)  # 2 removed on purpose
    assert count.observe(10, 0.003) == 0
    assert count.observe(9, 0.004) == 1
    assert count.lost == 4 and count.expected == 9


# -- overlap worker and timings -----------------------------------------------------------------------
def test_switch_interval_is_lowered_inside_and_restored_after():
    before = sys.getswitchinterval()
    with switch_interval(5e-5):
        assert sys.getswitchinterval() == pytest.approx(min(before, 5e-5), abs=1e-6)  # whole microseconds
    assert sys.getswitchinterval() == before
    with pytest.raises(ZeroDivisionError):
        with switch_interval(5e-5):
            1 / 0
    assert sys.getswitchinterval() == before


def test_overlap_worker_runs_the_work_beside_the_call_and_closes():
    before = sys.getswitchinterval()
    seen = {}
    started = threading.Event()

    def work():
        seen["thread"] = threading.current_thread().name
        seen["switch"] = sys.getswitchinterval()
        started.set()

    def engine_call(before_call):
        before_call()
        assert started.wait(5.0)  # the work runs while the "engine" has not returned
        seen["engine_thread"] = threading.current_thread().name

    with OverlapWorker() as worker:
        assert not any(t.name.startswith("bedload-fluid") for t in threading.enumerate())  # started on first use
        worker.run_beside(engine_call, work)
        assert seen["thread"].startswith("bedload-fluid") and seen["engine_thread"] == threading.current_thread().name
        assert seen["switch"] == pytest.approx(min(before, 5e-5), abs=1e-6)
        assert sys.getswitchinterval() == before
        with pytest.raises(ValueError, match="from the worker"):
            worker.run_beside(lambda before_call: before_call(), lambda: (_ for _ in ()).throw(
                ValueError("from the worker")))
    assert not any(t.name.startswith("bedload-fluid") for t in threading.enumerate())
    with pytest.raises(RuntimeError, match="closed"):
        worker.run_beside(engine_call, work)


def test_timings_add_the_time_of_each_block():
    timings = Timings(("dem", "fluid"))
    with timings.timer("dem"):
        threading.Event().wait(0.02)
    assert 0.02 <= timings["dem"] < 1.0 and timings["fluid"] == 0.0
    timings.reset()
    assert timings == {"dem": 0.0, "fluid": 0.0}


@pytest.mark.parametrize("nx", [2, 9, 64])
def test_x_average_of_a_column_alone_is_that_of_the_stack(nx):
    # the coupler averages the work of the fluctuating drag apart from the other sources in
    # serial runs: a column alone must come out as numpy's mean of the whole stack gives it
    # (which adds along x cell by cell; its pairwise summation of a contiguous column would not)
    rng = np.random.default_rng(nx)
    cells = rng.normal(size=(12, nx, 7)) * 10.0 ** rng.integers(-8, 8, size=(12, nx, 7))
    stack = np.broadcast_to(cells.mean(axis=1, keepdims=True), cells.shape)
    assert np.array_equal(x_average(cells), stack)
    assert np.array_equal(x_average(cells[..., 6:7].copy()), stack[..., 6:7])
    assert np.array_equal(x_average(cells[..., :6].copy()), stack[..., :6])


def test_sum_over_ranks_keeps_the_order_of_a_transposed_array():
    """Ranks.sum on a real (one-rank) communicator returns the array itself for any memory
    layout: a transposed view, a sliced one and a C-ordered one, element by element (its
    result buffer once took the strides of a transposed input and read the sums in the wrong
    order on two ranks)."""
    MPI = pytest.importorskip("mpi4py.MPI")
    from coupling.coupler.ranks import Ranks

    ranks = Ranks(MPI.COMM_SELF)
    block = np.arange(24.0).reshape(4, 6)
    for array in (block.T, block[:, ::2], block.T.reshape(6, 4, 1), block):
        summed = ranks.sum(array)
        assert summed.shape == array.shape
        assert np.array_equal(summed, array)


# -- fluid fields at the cell centres ----------------------------------------------------------------
def _bits(a):
    return np.ascontiguousarray(a, dtype=float).view(np.uint64)


@pytest.mark.parametrize("nx, stretching, bed", [(1, 1.0, "rough_wall"), (1, 1.08, "rough_wall"), (3, 1.1, "rough_wall"),
                                                 (1, 1.0, "no_slip"), (2, 1.05, "no_slip")])
def test_field_cache_gives_the_fields_of_cfd_diagnostics_to_the_bit(nx, stretching, bed):
    """The coupler's fluid fields (``fields.FluidFieldCache``: np.gradient's coefficients
    computed once, U itself as the cell velocity of one column) are those of
    ``cfd.diagnostics.cell_velocity`` and ``centre_velocity_gradient`` bit for bit, on uniform
    and stretched grids, over a rough wall and a no-slip bottom in a deposit."""
    from cfd.config import FlowConfig
    from cfd.diagnostics import cell_velocity, centre_velocity_gradient
    from cfd.solver import FlowModel
    from cfd.state import FlowState

    from coupling.coupler.fields import FluidFieldCache

    y_bottom = 0.0 if bed == "rough_wall" else -0.01
    grid = Grid(length_x=0.1, nx=nx, depth=0.04, ny=24, stretching=stretching, y_bottom=y_bottom)
    config = FlowConfig(slope=0.01, depth=0.04, bed=bed)
    flow = FlowModel(grid, config)
    rng = np.random.default_rng(nx + int(100 * stretching))
    V = rng.normal(size=(grid.ny + 1, nx)) * 1e-3 if nx > 1 else np.zeros((grid.ny + 1, 1))
    V[0] = V[-1] = 0.0
    flow.set_state(FlowState(U=rng.uniform(-0.1, 0.6, size=(grid.ny, nx)), V=V,
                             k=rng.uniform(1e-5, 1e-3, size=(grid.ny, nx)),
                             eps=rng.uniform(1e-5, 1e-2, size=(grid.ny, nx)), P=np.zeros((grid.ny, nx))))
    C = rng.uniform(0.0, 0.5, size=(grid.ny, nx))
    kappa = config.constants.kappa
    fields, names, stack = FluidFieldCache(grid, flow, kappa, bed == "rough_wall").get(C)
    s = flow.state
    U_c, V_c = cell_velocity(s.U, s.V)
    u_star = flow.wall_shear_velocity(U_c[0]) if bed == "rough_wall" else None
    expected = {"U": U_c, "V": V_c, "k": s.k, "eps": s.eps, "nu_t": flow.eddy_viscosity(),
                "dUdy": centre_velocity_gradient(grid, U_c, u_star, kappa), "C": C}
    assert names == list(expected)
    for c, name in enumerate(names):
        assert np.array_equal(_bits(fields[name]), _bits(expected[name])), name
        assert np.array_equal(_bits(stack[c]), _bits(expected[name].ravel())), name


@pytest.mark.parametrize("spacing", ["uniform", "stretched", "random"])
def test_centre_gradient_is_numpys_gradient_to_the_bit(spacing):
    from coupling.coupler.fields import CentreGradient

    rng = np.random.default_rng(7)
    if spacing == "uniform":  # exactly uniform: numpy takes its scalar-spacing formula
        y = 0.25 * np.arange(12.0)
    elif spacing == "stretched":
        y = np.cumsum(1.07 ** np.arange(12.0))
    else:
        y = np.cumsum(rng.uniform(0.1, 2.0, size=12))
    gradient = CentreGradient(y)
    assert gradient.uniform == (spacing == "uniform")
    for f in (rng.normal(size=(12, 1)), rng.normal(size=(12, 5)) * 1e-3, np.zeros((12, 2))):
        assert np.array_equal(_bits(gradient(f)), _bits(np.gradient(f, y, axis=0)))


def test_exchange_record_sums_as_float64_arrays_would_and_keeps_its_state():
    """The record's sums (Python floats) are those of float64 arrays added element by element;
    ``state_dict`` gives them as arrays, and a record loaded from it goes on alike."""
    rng = np.random.default_rng(4)
    exchanges = [Exchange(rng.normal(size=2) * 1e-7, rng.normal(size=2) * 1e-7, components)
                 for components in (1, 2, 2, 1, 2)]
    record = ExchangeRecord()
    total, scale = np.zeros(2), np.zeros(2)
    for exchange in exchanges[:3]:
        record.add(exchange)
        c = exchange.components
        total[:c] += exchange.particles[:c] + exchange.fluid[:c]
        scale[:c] += np.abs(exchange.particles[:c])
    state = record.state_dict()
    assert state["sum"].dtype == state["scale"].dtype == np.float64
    assert state["sum"].tobytes() == total.tobytes() and state["scale"].tobytes() == scale.tobytes()
    assert state["intervals"] == 3 and state["max"] == max(e.relative_error for e in exchanges[:3])
    resumed = ExchangeRecord()
    resumed.load_state_dict(state)
    for exchange in exchanges[3:]:
        record.add(exchange)
        resumed.add(exchange)
    assert resumed.cumulative == record.cumulative
    final = record.state_dict()
    assert record.cumulative == float(np.max(np.abs(final["sum"]))) / float(np.max(final["scale"]))


@pytest.mark.parametrize("particles, fluid", [
    ([2e-7, -3e-8], [-2e-7 + 1e-21, 3e-8]), ([0.0, 0.0], [1e-9, -2e-9]), ([np.nan, 1e-7], [0.0, -1e-7]),
    ([1e-7, np.nan], [-1e-7, 0.0]), ([-0.0, 5e-8], [0.0, np.inf]), ([1e-7, 2e-7], [np.nan, -2e-7])])
@pytest.mark.parametrize("components", [1, 2])
def test_exchange_relative_error_is_numpys_max_over_the_components(particles, fluid, components):
    """max |p + f| / max |p| over the components as numpy computes it (NaN where one is; a zero
    scale divides by 1), in Python floats; the record takes the same number."""
    p, f = np.array(particles)[:components], np.array(fluid)[:components]
    with np.errstate(invalid="ignore"):
        expected = float(np.max(np.abs(p + f))) / (float(np.max(np.abs(p))) or 1.0)
    exchange = Exchange(np.array(particles), np.array(fluid), components)
    record = ExchangeRecord()
    record.add(exchange)
    for got in (exchange.relative_error, record.max):
        assert type(got) is float and np.float64(got).tobytes() == np.float64(expected).tobytes()
