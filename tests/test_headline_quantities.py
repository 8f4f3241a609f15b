"""One definition per headline quantity: the depth-mean velocity, the log law, the kappa
diagnostic, the Shields number, Phi and the bed-load laws (DESIGN 7; issue 13, point 2).

The expected values are written out here: the depth mean as the midpoint sum plus the wall
cell's log-law integral (u*/kappa) d_1 (ln(30 d_1/k_s) - 1), the laws as numbers worked out
by hand from the published formulas. The summary's, verify's and the report's depth means
are taken where each of them takes it: the ``U_mean`` column and ``summary.json`` of a real
(tiny) coupled run, the report's loader on that run directory without its summary, and
verify's clear-water check.
"""

from __future__ import annotations

import json
import math
import shutil

import h5py
import numpy as np
import pytest

from cfd.config import BedCondition, FlowConfig
from cfd.diagnostics import (
    depth_mean_velocity,
    kappa_diagnostic_profile,
    log_law_depth_mean,
    log_law_velocity,
)
from cfd.grid import Grid

from coupling.config.case import Case
from coupling.config.sediment import shields_number, transport_number
from coupling.driver.run import Run
from coupling.tools import verify
from coupling.tools.report import load_run
from coupling.tools.report.laws import BEDLOAD_LAWS

KAPPA = 0.41
# depth means of the same profile by the same arithmetic in another order: round-off of a
# sum of ~32 terms and of a mean over a few records, far below any physical difference
# (the midpoint value of the wall cell differs from its log-law mean by ~0.2 % of U_m)
ROUND_OFF = 1e-12


def hand_depth_mean(y_faces, U, roughness, kappa=KAPPA):
    """Midpoint sum over cells 2..ny plus the wall cell's log-law integral, over the depth.

    u* is the wall function's: U_1 = (u*/kappa) ln(30 y_1/k_s) at the first centre
    y_1 = d_1/2 (the bed at y = 0); the log law integrates over [0, d_1] to
    (u*/kappa) d_1 (ln(30 d_1/k_s) - 1).
    """
    y_faces = np.asarray(y_faces, dtype=float)
    assert y_faces[0] == 0.0
    heights = np.diff(y_faces)
    d1 = heights[0]
    y1 = 0.5 * d1
    u_star = kappa * U[0] / math.log(30.0 * y1 / roughness)
    wall_cell = u_star / kappa * d1 * (math.log(30.0 * d1 / roughness) - 1.0)
    midpoint = sum(float(U[j]) * float(heights[j]) for j in range(1, len(heights)))
    return (wall_cell + midpoint) / float(y_faces[-1] - y_faces[0])


# -- the summary, the report and verify agree on the same stored profile --------------
@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A real coupled run (LIGGGHTS), 0.02 s spin-up and 0.05 s measured, profiles every 0.01 s."""
    case = Case(name="tiny").replace(domain={"length_x": 0.05, "width": 0.03}, run={"sim_time": 0.05},
                                     supply={"max_spinup": 0.02, "min_spinup": 0.01},
                                     output={"profile_every": 0.01})
    out = tmp_path_factory.mktemp("tiny") / "run"
    summary = Run(case, out, progress=False).execute()
    assert summary["stop_reason"] == "stop_time"
    return case, out, summary


def test_summary_depth_mean_is_midpoint_plus_wall_cell_log_law(tiny_run):
    case, out, summary = tiny_run
    with h5py.File(out / "run.h5", "r") as h5:
        y_faces = h5["grid/y_faces"][...]
        U_rows, U_mean_rows = h5["profiles/U"][...], h5["profiles/U_mean"][...]
        phase = h5["profiles/phase"][...]
    assert len(U_rows) >= 5 and np.any(phase == 1) and np.any(phase == 0)
    expected = np.array([hand_depth_mean(y_faces, U, case.roughness) for U in U_rows])
    np.testing.assert_allclose(U_mean_rows, expected, rtol=ROUND_OFF, atol=0)
    # the summary's U_mean is the mean over the measured records
    assert summary["U_mean"] == pytest.approx(np.mean(expected[phase == 1]), rel=ROUND_OFF, abs=0)


def test_report_depth_mean_of_the_stored_profile(tiny_run, tmp_path):
    """Without summary.json the report computes U_mean itself, on the grid and flow settings it
    rebuilds from run.h5; it equals the hand value of the measured-phase mean profile and, the
    depth mean being linear in U, the summary's mean of the per-record depth means."""
    case, out, summary = tiny_run
    bare = tmp_path / "bare"
    shutil.copytree(out, bare)
    (bare / "summary.json").unlink()
    run = load_run(bare)
    with h5py.File(out / "run.h5", "r") as h5:
        y_faces = h5["grid/y_faces"][...]
        measured = h5["profiles/phase"][...] == 1
        U_profile = h5["profiles/U"][...][measured].mean(axis=0)
    expected = hand_depth_mean(y_faces, U_profile, case.roughness)
    assert run.U_mean == pytest.approx(expected, rel=ROUND_OFF, abs=0)
    assert run.U_mean == pytest.approx(summary["U_mean"], rel=ROUND_OFF, abs=0)
    # with the summary, the report shows the summary's number
    assert load_run(out).U_mean == json.loads((out / "summary.json").read_text())["U_mean"]


def test_verify_depth_mean_of_the_clear_water_solution():
    """verify's clear_water_log_law check measures the hand depth mean of the same steady
    clear-water flow of case S1 (solved here again; the solver is deterministic)."""
    from cfd.solver import FlowModel

    case = Case()
    flow = FlowModel(case.fluid_grid(), case.flow_config())
    flow.solve_steady()
    expected = hand_depth_mean(flow.grid.y_faces, flow.state.U[:, 0], case.roughness)
    check = verify.check_clear_water_log_law()
    assert check["measured"] == pytest.approx(expected, rel=ROUND_OFF, abs=0)


# -- the depth mean on its own -------------------------------------------------------------
def test_depth_mean_on_a_stretched_rough_wall_grid():
    grid = Grid(length_x=0.1, nx=3, depth=0.04, ny=12, stretching=1.1)
    config = FlowConfig(slope=0.03, depth=0.04, roughness=0.005)
    rng = np.random.default_rng(4)
    U = 0.5 + rng.uniform(0.0, 1.0, (grid.ny, 1)) * np.ones((1, grid.nx))  # x-uniform
    assert depth_mean_velocity(grid, U, config) == pytest.approx(
        hand_depth_mean(grid.y_faces, U[:, 0], 0.005), rel=ROUND_OFF, abs=0)
    # without the settings: the plain midpoint rule
    assert depth_mean_velocity(grid, U) == pytest.approx(np.sum(U[:, 0] * np.diff(grid.y_faces)) / 0.04,
                                                         rel=ROUND_OFF, abs=0)


def test_depth_mean_on_an_erodible_bed_is_over_the_water_column():
    """No-slip bottom 1 cm below the bed level: the cells whose centre lies below y = 0 are in
    the deposit and not part of the depth mean."""
    grid = Grid(length_x=0.1, nx=1, depth=0.04, ny=10, y_bottom=-0.01)  # cells of 5 mm
    config = FlowConfig(slope=0.03, depth=0.04, roughness=0.005, bed=BedCondition.NO_SLIP)
    U = np.arange(1.0, 11.0)[:, None]  # 1, 2, ..., 10 m/s; cells 3..10 lie above y = 0
    assert depth_mean_velocity(grid, U, config) == pytest.approx(sum(range(3, 11)) / 8, rel=ROUND_OFF)


def test_depth_mean_of_the_exact_log_law_is_its_analytic_mean():
    """U = log law at the centres of a fine uniform grid (dy = h/400): the wall cell is exact,
    the midpoint rule over the other cells overestimates the integral of ln y by
    sum_j dy^3/(24 y_j^2) = dy (pi^2/2 - 4)/24 (y_j = (j - 1/2) dy, j >= 2), so the depth mean
    exceeds (u*/kappa)(ln(30 h/k_s) - 1) by (u*/kappa)(dy/h)(pi^2/2 - 4)/24 to leading order;
    the next term, dy (u*/kappa) sum_j 1/(80 (j - 1/2)^4) / h, is 2 % of it."""
    h, ks, u_star, ny = 0.0385, 0.005, 0.1064, 400
    grid = Grid(length_x=0.1, nx=1, depth=h, ny=ny)
    config = FlowConfig(slope=0.03, depth=h, roughness=ks)
    U = log_law_velocity(grid.y_centres, u_star, ks)[:, None]
    analytic = u_star / KAPPA * (math.log(30 * h / ks) - 1)   # 1.1529 m/s
    midpoint_error = u_star / KAPPA / ny * (math.pi ** 2 / 2 - 4) / 24   # 2.5e-5 m/s
    excess = depth_mean_velocity(grid, U, config) - analytic
    assert excess == pytest.approx(midpoint_error, rel=0.05)


# -- the laws against numbers worked out by hand -------------------------------------------
def test_log_law_and_its_depth_mean():
    u_star, ks = 0.1, 0.005
    # zero at y = k_s/30, u*/kappa at y = e k_s/30
    assert log_law_velocity(ks / 30, u_star, ks) == pytest.approx(0.0, abs=1e-15)
    assert log_law_velocity(math.e * ks / 30, u_star, ks) == pytest.approx(0.1 / 0.41, rel=1e-14)
    # S1: h = 3.85 cm, k_s = d = 5 mm, u* = 0.10645 m/s: ln(231) = 5.44242, U_m = 1.15335 m/s
    assert log_law_depth_mean(0.10644505624969156, 0.0385, 0.005) == pytest.approx(1.153350, rel=1e-6)


def test_kappa_diagnostic_by_hand():
    # kappa y (-<uv>/nu_t)/u* = 0.41 * 0.01 m * (0.01 / 0.001) 1/s / 0.1 m/s = 0.41
    assert kappa_diagnostic_profile(0.01, 0.01, 0.001, 0.1) == pytest.approx(0.41, rel=1e-14)
    assert kappa_diagnostic_profile(0.01, 0.01, 0.001, 0.1, kappa=1.0) == pytest.approx(1.0, rel=1e-14)
    assert np.isnan(kappa_diagnostic_profile(0.01, 0.01, -1e-6, 0.1))


def test_shields_number_and_phi_of_case_S1():
    """S1 (DESIGN 7): tau* = h i_b / ((s - 1) d) = 0.0385 * 0.03 / (1.6 * 0.005) = 0.144375;
    Phi = 5.21e-4 / sqrt(1.6 * 9.81 * 0.005^3) = 5.21e-4 / 1.40071e-3 = 0.371953."""
    u_star = math.sqrt(9.81 * 0.0385 * 0.03)
    assert shields_number(u_star, 2.6, 9.81, 0.005) == pytest.approx(0.144375, rel=1e-12)
    assert Case().shields == pytest.approx(0.144375, rel=1e-12)
    assert float(transport_number(5.21e-4, 0.005, 2.6, 9.81)) == pytest.approx(0.371953, rel=1e-5)


@pytest.mark.parametrize("name, tau, phi", [
    # 8 (0.144375 - 0.047)^1.5 = 8 * 0.097375^1.5 = 8 * 0.0303860
    ("Meyer-Peter & Müller", 0.144375, 0.243087),
    # 3.97 (0.3 - 0.0495)^1.5 = 3.97 * 0.2505^1.5 = 3.97 * 0.125375
    ("Wong & Parker", 0.3, 0.497739),
    # 5.7 (0.1 - 0.045)^1.5 = 5.7 * 0.055^1.5 = 5.7 * 0.0128986
    ("Fernandez Luque & van Beek", 0.1, 0.0735223),
    # 12 sqrt(0.3) (0.3 - 0.05) = 12 * 0.547723 * 0.25
    ("Nielsen", 0.3, 1.643168),
    # 12 * 0.5^1.5 = 12 * 0.353553
    ("Wilson", 0.5, 4.242641),
])
def test_bedload_laws_by_hand(name, tau, phi):
    assert float(BEDLOAD_LAWS[name](tau)) == pytest.approx(phi, rel=1e-5)


@pytest.mark.parametrize("name, critical", [("Meyer-Peter & Müller", 0.047), ("Wong & Parker", 0.0495),
                                            ("Fernandez Luque & van Beek", 0.045), ("Nielsen", 0.05)])
def test_no_transport_below_the_critical_shields_number(name, critical):
    assert float(BEDLOAD_LAWS[name](0.99 * critical)) == 0.0
    assert float(BEDLOAD_LAWS[name](1.01 * critical)) > 0.0
