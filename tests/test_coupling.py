"""Coupling invariants on the real LIGGGHTS (issue "Two-way coupling").

Every run here goes through the real engine via the ctypes wrapper and the coupler;
the tolerances are stated where they are used.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from coupling.config.case import Case
from coupling.coupler.coupler import Coupler
from coupling.engine.bed import MOBILE_TYPE
from coupling.engine.liggghts import Liggghts
from coupling.tools import verify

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
    with Liggghts(tmp_path / "log") as lmp:
        c = Coupler(case, lmp)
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


def _positions(tmp_path, name, seed, overlap=True):
    case = small_case(run={"seed": seed, "overlap": overlap})
    with Liggghts(tmp_path / f"{name}.log") as lmp:
        c = Coupler(case, lmp)
        assert (c._worker is not None) == overlap
        _flying_grains(c, 40)
        for _ in range(100):
            c.step()
        ids = lmp.atom_array("id")
        order = np.argsort(ids)
        return lmp.atom_array("x")[order].copy(), c.flow.state.U.copy()


def test_same_seed_gives_identical_results(tmp_path):
    x1, U1 = _positions(tmp_path, "a", seed=5)
    x2, U2 = _positions(tmp_path, "b", seed=5)
    x3, _ = _positions(tmp_path, "c", seed=6)
    assert np.array_equal(x1, x2) and np.array_equal(U1, U2)
    assert x1.shape != x3.shape or not np.array_equal(x1, x3)


def test_overlapping_fluid_and_dem_changes_nothing(tmp_path):
    """run.overlap advances the fluid in a worker thread while LIGGGHTS runs: the
    results must be bit-identical to the sequential order."""
    x1, U1 = _positions(tmp_path, "a", seed=5, overlap=True)
    x2, U2 = _positions(tmp_path, "b", seed=5, overlap=False)
    assert np.array_equal(x1, x2) and np.array_equal(U1, U2)


def test_one_way_log_law_flow_is_not_changed_by_the_grains(tmp_path):
    case = small_case(coupling={"flow": "log_law"})
    with Liggghts(tmp_path / "log") as lmp:
        c = Coupler(case, lmp)
        U0 = c.flow.state.U.copy()
        _flying_grains(c, 60)
        for _ in range(100):
            c.step()
        assert np.array_equal(c.flow.state.U, U0)
        # the imposed flow is the rough-wall log law with u* = sqrt(g h i_b)
        y = c.grid.y_centres
        u_star = case.shear_velocity
        expected = u_star / 0.41 * np.log(30 * y / case.roughness)
        assert c.flow.state.U[:, 0] == pytest.approx(expected, rel=1e-12)
        assert np.mean(c.sample.u) > 0.05  # the grains are carried by it


def test_erodible_bed_under_log_law_flow(tmp_path):
    """The appendix's demonstration: an erodible bed of three layers under a given log-law
    flow (collision model); grains near the surface move, deep ones stay at rest."""
    case = small_case(particles={"model": "collision", "drag_law": "di_felice"},
                      bed={"kind": "erodible", "erodible_layers": 3},
                      flow={"slope": 0.05, "depth": 0.04}, coupling={"flow": "log_law"}, supply={"q_s": 0.0})
    with Liggghts(tmp_path / "log") as lmp:
        c = Coupler(case, lmp)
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
    with Liggghts(tmp_path / "log") as lmp:
        c = Coupler(case, lmp)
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
