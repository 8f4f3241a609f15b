"""Coupling invariants on the real LIGGGHTS (issue "Two-way coupling").

Every run here goes through the real engine via the ctypes wrapper and the coupler;
the tolerances are stated where they are used.
"""

from __future__ import annotations

import logging
import math
import sys
import threading

import numpy as np
import pytest

from coupling.config.case import Case
from coupling.coupler.coupler import Coupler
from coupling.coupler.overlap import GIL_SWITCH_INTERVAL
from coupling.engine.bed import BED_TYPE, MOBILE_TYPE
from coupling.engine.liggghts import Liggghts
from coupling.tools import verify
from coupling.tools.common import resolve_case
from tests.test_coupler_parts import _dem_gravity

SMALL = {"domain": {"length_x": 0.1, "width": 0.03}}


def small_case(**sections) -> Case:
    base = Case(name="small").replace(**SMALL)
    return base.replace(**sections) if sections else base


def test_action_equals_reaction_in_every_interval(tmp_path):
    """Grain momentum change measured in LIGGGHTS, less gravity, equals minus the fluid's
    impulse in each of 10 intervals: 1e-10 relative (round-off of sums of ~30 terms)."""
    check = verify.check_momentum_exchange(tmp_path)
    assert check["passed"], check
    assert check["measured"] <= 1e-10


def test_terminal_settling_velocity_within_one_percent(tmp_path):
    """One grain released in still water through LIGGGHTS and the coupler (``verify``'s check).

    Expected value solved here from the drag law of DESIGN 4.1 written out, not from
    ``coupling.kernels.drag``: weight less buoyancy = drag,
    (s - 1) rho (pi/6) d^3 g = 1/2 rho (0.4 + 24 nu/(w d)) (pi/4) d^2 w^2, solved for w by
    bisection. The 1 % tolerance is the requirement of the check (the grain has fallen 0.6 s,
    some 6 response times w/g' of the implicit drag, so it is at terminal speed to far better
    than that)."""
    check = verify.check_settling_velocity(tmp_path)
    case = verify.settling_case()
    p, f = case.particles, case.flow
    d, s, nu = p.diameter, p.density / f.density, f.viscosity
    g = f.gravity * math.sqrt(1 - f.slope ** 2)

    def excess_drag(w):  # drag minus submerged weight, per unit (pi/8) rho d^2
        return (0.4 + 24.0 * nu / (w * d)) * w * w - 4.0 / 3.0 * (s - 1.0) * g * d

    lo, hi = 1e-6, 10.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if excess_drag(mid) < 0 else (lo, mid)
    expected = 0.5 * (lo + hi)
    assert expected == pytest.approx(0.50550, abs=1e-5)  # the hand value of verify's docstring
    assert check["expected"] == pytest.approx(expected, rel=1e-12)
    assert check["measured"] == pytest.approx(expected, rel=0.01), check


def _flying_grains(c: Coupler, n: int):
    d = c.case.particles.diameter
    lo = c.bed_facts.crest_level + 1.5 * d
    c.add_grains(n, y_range=(lo, lo + 4 * d))


@pytest.mark.parametrize("model", ["saltation", "collision"])
def test_grain_contacts_only_in_the_collision_model(tmp_path, model):
    case = small_case(particles={"model": model})
    with Liggghts(tmp_path / "log") as lmp, Coupler(case, lmp) as c:
        # a dense cloud: 150 grains in 0.1 x 0.03 x 0.02 m (about 9 % solid fraction)
        _flying_grains(c, 150)
        contacts = []
        for i in range(300):
            c.step()
            if i % 10 == 0:
                contacts.append(c.dem.grain_contacts())
        in_flight = int(np.sum(c.sample.y > c.bed_facts.crest_level - c.dem.y_origin + c.case.particles.diameter))
    assert in_flight > 20
    if model == "saltation":
        assert max(contacts) == 0
    else:
        assert max(contacts) > 0


def _positions(tmp_path, name, seed, overlap=True, seen=None):
    """Grain positions and U after 100 intervals; ``seen`` (a list) gets the switch interval
    and the thread of every interval hook, and the switch interval before and after."""
    case = small_case(run={"seed": seed, "overlap": overlap})
    seen = [] if seen is None else seen
    before = sys.getswitchinterval()
    with Liggghts(tmp_path / f"{name}.log") as lmp, Coupler(case, lmp) as c:
        assert sys.getswitchinterval() == before  # the constructor leaves the process alone
        assert (c.worker is not None) == overlap
        c.add_interval_hook(lambda cc: seen.append((sys.getswitchinterval(), threading.current_thread().name)))
        _flying_grains(c, 40)
        for _ in range(100):
            c.step()
        seen.append(("after", sys.getswitchinterval()))
        ids = lmp.atom_array("id")
        order = np.argsort(ids)
        result = lmp.atom_array("x")[order].copy(), c.flow.state.U.copy()
    seen.append(("threads", [t.name for t in threading.enumerate()]))
    return result


def test_same_seed_gives_identical_results(tmp_path):
    x1, U1 = _positions(tmp_path, "a", seed=5)
    x2, U2 = _positions(tmp_path, "b", seed=5)
    x3, _ = _positions(tmp_path, "c", seed=6)
    assert np.array_equal(x1, x2) and np.array_equal(U1, U2)
    assert x1.shape != x3.shape or not np.array_equal(x1, x3)


def test_overlapping_fluid_and_dem_changes_nothing(tmp_path):
    """run.overlap advances the fluid in a worker thread while LIGGGHTS runs: the
    results must be bit-identical to the sequential order. The lowered switch interval
    holds only while an overlapped interval runs, and closing the coupler ends the thread."""
    before = sys.getswitchinterval()
    seen_overlap, seen_serial = [], []
    x1, U1 = _positions(tmp_path, "a", seed=5, overlap=True, seen=seen_overlap)
    x2, U2 = _positions(tmp_path, "b", seed=5, overlap=False, seen=seen_serial)
    assert np.array_equal(x1, x2) and np.array_equal(U1, U2)
    hooks = seen_overlap[:-2]
    assert len(hooks) == 100
    # the interpreter keeps the switch interval in whole microseconds
    lowered = pytest.approx(min(before, GIL_SWITCH_INTERVAL), abs=1e-6)
    assert all(switch == lowered and thread.startswith("bedload-fluid") for switch, thread in hooks), hooks[:3]
    assert all(switch == before and thread == threading.main_thread().name for switch, thread in seen_serial[:-2])
    assert seen_overlap[-2] == ("after", before) and seen_serial[-2] == ("after", before)
    assert not any(name.startswith("bedload-fluid") for name in seen_overlap[-1][1])


def test_one_way_log_law_flow_reaches_the_grains_at_their_heights(tmp_path):
    """One-way coupling to the imposed log law (``coupling.flow = "log_law"``, no fluctuations):
    in every interval each grain sees U(y) = (u*/kappa) ln(30 y/k_s), u* = sqrt(g h i_b), at
    its own height above the bed level, up to the error of linear interpolation between cell
    centres (the flow lives at the centres): for ln y between centres y_j < y_j+1 that error
    is at most (u*/kappa) (y_j+1 - y_j)^2 / (8 y_j^2), the maximum of |U''| dy^2/8. (Replaces
    a test that the imposed flow stays unchanged, which holds by construction: the imposed
    flow's ``advance`` only moves its clock.) The heights are measured here from the engine's
    atom positions: y = y_DEM - (crest - 0.25 d), the crest the mean top of the frozen bed
    grains (DESIGN 4.3). The grains are carried by the flow and lag it."""
    case = small_case(coupling={"flow": "log_law"}, dispersion={"enabled": False})
    f, d = case.flow, case.particles.diameter
    u_star = math.sqrt(f.gravity * f.depth * f.slope)
    with Liggghts(tmp_path / "log") as lmp, Coupler(case, lmp) as c:
        yc = c.grid.y_centres
        bed = lmp.atom_array("type") == BED_TYPE
        bed_level = float(np.mean(lmp.atom_array("x")[bed, 1] + 0.5 * d)) - case.bed.crest_offset * d
        _flying_grains(c, 60)
        worst, checked, grain_u, seen_u = -math.inf, 0, [], []
        for i in range(100):
            mobile = lmp.atom_array("type") == MOBILE_TYPE
            height = dict(zip(lmp.atom_array("id")[mobile].tolist(), lmp.atom_array("x")[mobile, 1] - bed_level))
            c.step()
            s = c.sample
            y = np.array([height[i] for i in s.ids.tolist()])
            expected = np.where(y > case.roughness / 30, u_star / 0.41 * np.log(30 * np.maximum(y, 1e-12) / case.roughness),
                                0.0)
            j = np.clip(np.searchsorted(yc, y) - 1, 0, yc.size - 2)
            between = (y > yc[0]) & (y < yc[-1])
            bound = np.where(between, u_star / 0.41 * (yc[j + 1] - yc[j]) ** 2 / (8 * yc[j] ** 2), 0.0) + 1e-12
            assert np.all(y < yc[-1])  # no grain above the last centre, where U is held constant
            worst = max(worst, float(np.max(np.abs(s.fluid_u - expected) / bound)))
            checked += y.size
            if i >= 50:
                grain_u.append(s.u.mean())
                seen_u.append(s.fluid_u.mean())
    assert checked == 6000
    assert worst <= 1.0, worst
    assert 0.05 < np.mean(grain_u) < np.mean(seen_u)


def test_erodible_bed_under_log_law_flow(tmp_path):
    """The appendix's demonstration: an erodible bed of three layers under a given log-law
    flow (collision model); grains near the surface move, deep ones stay at rest."""
    case = small_case(particles={"model": "collision", "drag_law": "di_felice"},
                      bed={"kind": "erodible", "erodible_layers": 3},
                      flow={"slope": 0.05, "depth": 0.04}, coupling={"flow": "log_law"}, supply={"q_s": 0.0})
    with Liggghts(tmp_path / "log") as lmp, Coupler(case, lmp) as c:
        assert c.bed_facts.n_deposit > 300
        assert c.grid.y_bottom < 0.0
        for _ in range(200):
            c.step()
        s = c.sample
        deep = s.y < -2 * case.particles.diameter
        top = s.y > -0.5 * case.particles.diameter
        assert deep.sum() > 50 and top.sum() > 10
        assert np.mean(np.abs(s.u[deep])) < 0.2 * np.mean(np.abs(s.u[top]))
        assert c.dem.grain_contacts() > 100


def test_two_way_coupling_slows_the_flow_and_the_budget_closes(tmp_path):
    """With grains in flight the depth-mean velocity falls below the clear-water value; the
    x-momentum budget of the fluid column (body force, bed shear, integrated particle force
    F_x/(rho(1-C)), tendency) closes within 1 % of the body force over a 1 s window."""
    case = small_case(supply={"q_s": 0.0})
    with Liggghts(tmp_path / "log") as lmp, Coupler(case, lmp) as c:
        U_clear = float(np.sum(c.flow.state.U[:, 0] * c.grid.dy) / case.flow.depth)
        _flying_grains(c, 80)
        for _ in range(1000):
            c.step()
        c.reset_budget()
        for _ in range(1000):
            c.step()
        budget = c.momentum_budget()
        U_coupled = float(np.sum(c.flow.state.U[:, 0] * c.grid.dy) / case.flow.depth)
    assert U_coupled < 0.98 * U_clear
    assert budget["particles"] < -0.02 * budget["body"]  # the grains hold the fluid back
    assert abs(budget["residual"]) < 0.01, budget


@pytest.mark.slow
def test_dense_erodible_two_way_run_exchanges_momentum_exactly_and_stays_stable(tmp_path):
    """Issue 11: a dense, colliding, erodible bed under the two-way k-epsilon flow (collision
    model, superficial Di Felice drag, two mobile layers on the frozen one, the fluid domain
    reaching into the deposit), 1 s simulated. In every interval the momentum the fluid
    equation applied (``cfd.state.AppliedExchange``, from its own terms) equals minus the drag
    impulse LIGGGHTS gave the grains (the half-kick accounting that ``momentum_exchange``
    verifies against the engine), to 1e-10 relative; the run stays stable: finite fields, the
    flow no faster than twice the initial log law, no grain lost, and a deposit that holds the
    fluid: K/(rho alpha) above 10/s in its cells (about 70/s with the superficial law)."""
    # the settled frozen layer: its grains' tops stand unevenly above the fluid bottom (the mean
    # crest), so the projection of the frozen volume into C is exercised; on the random dense
    # layer every top is at the crest and no frozen volume lies inside the fluid domain
    # the contacts of the built-in erodible cases (E1-E6: E = 5 MPa, DEM step 2e-5 s)
    erodible = resolve_case("E1")
    case = small_case(particles={"model": "collision", "drag_law": "di_felice",
                                 "youngs_modulus": erodible.particles.youngs_modulus},
                      bed={"kind": "erodible", "erodible_layers": 2, "layout": "settled"},
                      domain={"length_x": 0.05, "width": 0.03},
                      flow={"slope": 0.035, "depth": 0.04}, supply={"q_s": 0.0},
                      dem={"timestep": erodible.dem.timestep})
    assert case.coupling.flow == "kepsilon" and case.coupling.two_way
    rho = case.flow.density
    worst, stiffness, counts = 0.0, 0.0, []
    with Liggghts(tmp_path / "log") as lmp, Coupler(case, lmp) as c:
        assert c.fluid_first and c.grid.y_bottom < 0.0
        assert c.frozen_volume.sum() > 0.0  # the frozen grains' tops are counted in C
        U_bound = 2.0 * float(np.max(c.flow.state.U))  # the initial log law above the deposit
        while c.time < 1.0 - 1e-9:
            c.step()
            error = c.exchange.relative_error
            worst = max(worst, error)
            assert error <= 1e-10, (c.time, error)
            alpha = 1.0 - c.sources.C
            stiffness = max(stiffness, float(np.max(c.sources.K / (rho * alpha))))
            s = c.flow.state
            assert np.all(np.isfinite(s.U)) and np.all(np.isfinite(s.k)) and np.all(np.isfinite(s.eps))
            assert float(np.max(np.abs(s.U))) <= U_bound, (c.time, float(np.max(np.abs(s.U))))
            if c.intervals % 100 == 0:
                counts.append(c.dem.grain_contacts())
        assert c.grains_lost == 0
        # colliding throughout (the saltation model has none): measured 103-105 contacts at
        # 0.1 s, then 10-27 as the flow works the two layers loose (2026-12-20, two versions)
        assert min(counts) > 0 and max(counts) > 50, counts
        contacts = counts[-1]
        assert c.exchange_record.max == worst and c.exchange_record.cumulative <= 1e-10
        logging.getLogger(__name__).info(
            "dense erodible run: max exchange error %.3g, cumulative %.3g, max K/(rho alpha) %.3g 1/s, "
            "%d contacts, max U %.4f m/s", worst, c.exchange_record.cumulative, stiffness, contacts,
            float(np.max(c.flow.state.U)))
    # a deposit: the drag relaxation rate of the fluid [1/s]
    assert stiffness > 10.0, stiffness


def test_shear_lift_reaches_the_engine_along_y_with_the_log_law_at_top_and_bottom(tmp_path):
    """With ``particles.shear_lift`` the engine's force hook holds the drag plus the lift of
    Wiberg & Smith (1985) along y, F_L = 1/2 rho C_L (pi/4) d^2 (U_T^2 - U_B^2) for a grain
    at rest, with U_T, U_B the rough-wall log law (u*/kappa) ln(30 y/k_s) at its top and
    bottom, written out here. The case is deep (h = 0.2 m) on a coarse uniform grid (8
    cells, first centre at h/16 = 12.5 mm) so that both points lie below the first cell
    centre, where the flow the coupler interpolates is the log law itself: agreement to
    round-off (1e-9 relative). Without the option the hook holds the drag alone."""
    depth = 0.2
    case = small_case(flow={"depth": depth}, grid={"ny": 8}, coupling={"flow": "log_law", "two_way": False},
                      dispersion={"enabled": False}, particles={"shear_lift": True}, supply={"q_s": 0.0})
    d = case.particles.diameter
    y_grain = 0.006
    with Liggghts(tmp_path / "log.liggghts") as lmp, Coupler(case, lmp) as c:
        assert c.grid.y_centres[0] > y_grain + 0.5 * d
        c.add_grains(1)
        row = int(np.flatnonzero(lmp.atom_array("type") == MOBILE_TYPE)[0])
        gid = int(lmp.atom_array("id")[row])
        lmp.atom_array("x")[row] = [0.03, c.dem.y_origin + y_grain, 0.015]
        lmp.atom_array("v")[row] = 0.0
        c.step()
        row = int(np.flatnonzero(lmp.atom_array("id") == gid)[0])
        written = lmp.fix_array("drag")[row].copy()
        drag = c.sample.drag[0]
    u_star = math.sqrt(9.81 * depth * 0.03)
    k_s = case.roughness

    def log_law(y):
        return u_star / 0.41 * math.log(30.0 * y / k_s)

    expected = 0.5 * 1000.0 * 0.2 * math.pi / 4.0 * d * d * (log_law(y_grain + 0.5 * d) ** 2
                                                               - log_law(y_grain - 0.5 * d) ** 2)
    print(f"lift {written[1] - drag[1]:.6e} N, expected {expected:.6e} N")
    assert written[1] - drag[1] == pytest.approx(expected, rel=1e-9)
    assert written[0] == drag[0] and written[2] == drag[2]


@pytest.mark.slow
def test_momentum_exchange_stays_exact_with_the_lift_on_a_2d_fluid(tmp_path):
    """The lift's reaction goes to the fluid's y-momentum: with nx = 2 (a V equation) the
    grains' momentum change less gravity equals minus the fluid's impulse, x and y, to
    1e-10 relative, with the lift on (verify's check, 30 grains in flight; the steady 2-D
    start of the fluid takes most of the minute)."""
    check = verify.check_momentum_exchange(tmp_path, intervals=5, grid={"nx": 2, "ny": 16},
                                           particles={"shear_lift": True})
    assert check["passed"], check


def test_terminal_settling_under_the_standard_drag_law(tmp_path):
    """The implicit drag of the coupler with ``drag_law = "standard"``: one light grain (3 mm,
    1190 kg/m3, like the PMMA of case SF1) released in still water through LIGGGHTS reaches
    the terminal speed of the standard drag curve, solved here by bisection from Clift,
    Grace & Weber (1978) Table 5.2 written out for its range 260 <= Re_p < 1500 (the grain
    settles at Re_p ~ 330, where the reference law would give 17 % more speed):
    (s - 1) rho (pi/6) d^3 g = 1/2 rho C_D (pi/4) d^2 w^2,
    log10 C_D = 1.6435 - 1.1242 w + 0.1558 w^2, w = log10(w d/nu).
    The 1 % tolerance is the requirement of verify's settling check (0.6 s is 10 response
    times w/g' of this grain)."""
    case = verify.settling_case().replace(particles={"drag_law": "standard", "diameter": 0.003,
                                                     "density": 1190.0})
    with Liggghts(tmp_path / "settling.log") as lmp, Coupler(case, lmp) as c:
        c.add_grains(1)
        row = np.flatnonzero(lmp.atom_array("type") == MOBILE_TYPE)[0]
        lmp.atom_array("x")[row, 1] = c.dem.y_origin + case.flow.depth - 0.02
        speeds = []
        while c.time < 0.7:
            c.step()
            if c.time > 0.6:
                speeds.append(c.sample.fluid_v[0] - c.sample.v[0])
    p, f = case.particles, case.flow
    d, s, nu = p.diameter, p.density / f.density, f.viscosity
    g = f.gravity * math.sqrt(1 - f.slope ** 2)

    def excess_drag(w):  # drag minus submerged weight, per unit (pi/8) rho d^2
        lw = math.log10(w * d / nu)
        c_d = 10.0 ** (1.6435 - 1.1242 * lw + 0.1558 * lw ** 2)
        return c_d * w * w - 4.0 / 3.0 * (s - 1.0) * g * d

    lo, hi = 260.0 * nu / d, 1500.0 * nu / d
    assert excess_drag(lo) < 0.0 < excess_drag(hi)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if excess_drag(mid) < 0 else (lo, mid)
    expected = 0.5 * (lo + hi)
    measured = float(np.mean(speeds))
    print(f"settling speed {measured:.5f} m/s, standard law {expected:.5f} m/s")
    assert measured == pytest.approx(expected, rel=0.01)


def test_the_drag_after_a_rebound_does_not_take_the_collision_back(tmp_path):
    """A grain dropped onto the bed in still water (no fluctuations), real LIGGGHTS: in the
    interval after its rebound (the grain free of contacts again) the implicit drag is
    -beta' (u_p + dt g_DEM), the target shifted by its weight alone, so its direction is
    that of u_p + dt g_DEM (g_DEM written out in ``test_coupler_parts._dem_gravity``).
    Were the last interval's mean non-drag force used, with the rebound's impulse J in it, the
    target would be u_p + dt g_DEM + J/m, J/m about the velocity change of the rebound: a
    direction 27 degrees off (cosine 0.89, measured with that estimate). The direction (no
    drag law needed: the fluid is at rest, F = -beta' target) is compared to 1e-9, round-off
    of a few operations."""
    case = small_case(coupling={"flow": "still", "two_way": False}, dispersion={"enabled": False})
    p, f = case.particles, case.flow
    g_dem = _dem_gravity(f.gravity, p.density, f.density, p.added_mass, f.slope, p.streamwise_gravity)
    with Liggghts(tmp_path / "log") as lmp, Coupler(case, lmp) as c:
        d = p.diameter
        c.add_grains(1, y_range=(c.bed_facts.crest_level + 0.8 * d, c.bed_facts.crest_level + 0.9 * d))
        c.step()
        row = int(np.flatnonzero(lmp.atom_array("type") == MOBILE_TYPE)[0])
        lmp.atom_array("v")[row] = (0.3, -0.3, 0.0)
        checked = 0
        v_before = -0.3
        for _ in range(60):
            row = int(np.flatnonzero(lmp.atom_array("type") == MOBILE_TYPE)[0])
            u_p = np.array(lmp.atom_array("v")[row])
            rebounded = v_before < 0.0 < u_p[1]
            force = np.array(lmp.atom_array("f")[row])
            free = np.allclose(force, np.array(lmp.fix_array("drag")[row]) + lmp.atom_array("rmass")[row] * g_dem,
                               rtol=0.0, atol=1e-12)
            c.step()
            if rebounded and free:
                row = int(np.flatnonzero(lmp.atom_array("type") == MOBILE_TYPE)[0])
                drag = np.array(lmp.fix_array("drag")[row])
                target = u_p + c.interval * g_dem
                cosine = -drag @ target / (np.linalg.norm(drag) * np.linalg.norm(target))
                assert cosine == pytest.approx(1.0, abs=1e-9), (drag, target)
                checked += 1
            v_before = u_p[1]
    assert checked >= 1
