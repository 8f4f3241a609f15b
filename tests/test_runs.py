"""Whole runs: the default command, the report on it, S1 with the saltation model (the collision
model: tests/test_runs_collision.py), the HDF5 file, and coupling-interval independence (real
LIGGGHTS throughout)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from coupling.config.case import Case, load_case
from coupling.driver.run import Run
from coupling.kernels import native

ROOT = Path(__file__).resolve().parents[1]


def bedload(*args, timeout=900):
    return subprocess.run([sys.executable, "-m", "coupling", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=timeout)


#: measured phase of the S1 saltation run [s] (after its spin-up of 10 s): the steady budget
#: is judged over it, and the flow still adjusts to the controller's last change of the grain
#: count over the first seconds, so it must be long against that. Measured (seed 1, E = 1 GPa,
#: from the profiles of an 8 s phase): the steady closure is +0.50 % over 10-12 s, +0.38 % over
#: 10-14 s and +0.17 % over 10-18 s; the sampling error of the closure (sqrt(2) sigma_M / T,
#: tests/test_erodible_two_way.py) is 0.19 % over 4 s, so the 1 % bound lies above its two-sided
#: 99 % point (0.48 %) and above the measured closure by 2.6 times
S1_MEASURED = 4.0
#: measured phase of the S1 collision run [s]: what it checks beyond the saltation run is the
#: spin-up's verdict for the collision model (since E = 1 GPa the supply is met, capacity 1.23
#: times it, README), which a 2 s mean of 110 grains resolves to a few per cent
S1_COLLISION_MEASURED = 2.0
#: the S1 collision run's least spin-up [s], shortened from the case's 10 s: the controller's
#: verdict and grain count are those of the whole case (seed 1: converged at 3 s with 113
#: grains, q_s 0.996 of the target; with the case's 10 s, 113 grains)
S1_COLLISION_MIN_SPINUP = 3.0


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    """`bedload run` of the default case with the S1 runs' measured phase: its run directory
    and summary. The default case is S1 with the saltation model
    (``test_the_default_case_is_S1_with_the_saltation_model``), so this one run is both the
    default command's run and the saltation run of S1."""
    out = tmp_path_factory.mktemp("default") / "run"
    proc = bedload("run", "--sim-time", f"{S1_MEASURED:g}", "--out", str(out), "--json", "--no-progress")
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, json.loads(proc.stdout.strip().splitlines()[-1])


def test_the_default_case_is_S1_with_the_saltation_model():
    """Everything but the name and the measured time: then the default run stands for S1's."""
    default, S1 = load_case(ROOT / "cases" / "default.toml"), load_case(ROOT / "cases" / "S1.toml")
    assert S1.particles.model == "saltation"
    assert default.replace(name="S1", run={"sim_time": S1.run.sim_time}).to_dict() == S1.to_dict()


def test_default_run_then_report(default_run, tmp_path):
    """`bedload run` of the default case (shortened measured phase) writes the run directory
    and the summary; `bedload report` on it writes every figure."""
    out, summary = default_run
    for key in ("case", "model", "sim_time", "n_mobile", "U_mean", "u_star", "shields", "q_s", "q_s_target",
                "H_mean", "H_max", "grain_contacts", "wall_time"):
        assert key in summary
    assert summary["case"] == "default" and summary["model"] == "saltation"
    assert summary["sim_time"] == pytest.approx(S1_MEASURED, abs=1e-9)
    # the fluid's bed as derived (bed.level = crest_offset by default: 0.25 d below the crest;
    # the measured zero plane of a monolayer settled on the floor 0.25-0.35 d below it)
    assert summary["bed_level"] == "crest_offset" and summary["sheltering"] is True
    assert summary["bed_level_offset"] == pytest.approx(0.25, abs=1e-9)
    assert 0.25 <= summary["zero_plane_offset"] <= 0.35
    assert summary["roughness"] == 0.005
    assert summary["kernels"] == native.kernels()  # the loops the run used (this environment's)
    assert json.loads((out / "summary.json").read_text()) == summary
    for name in ("run.h5", "run.log", "liggghts.log", "journal.in"):
        assert (out / name).is_file()
    with h5py.File(out / "run.h5", "r") as h5:
        case = json.loads(h5.attrs["case"])
        assert h5.attrs["kernels"] == summary["kernels"]
        assert case == Case().replace(**{k: v for k, v in case.items() if k != "name"}).to_dict() | {
            "name": "default"}
        assert h5["profiles/U"].shape[1] == case["grid"]["ny"]
        assert np.all(np.diff(h5["profiles/time"][:]) > 0)
        assert "statistics/u_p" in h5 and "snapshots/particles" in h5
        bed = h5["bed"].attrs
        assert bed["level"] == "crest_offset" and bed["roughness"] == 0.005
        assert bed["bed_level_offset"] == pytest.approx(0.25 * 0.005, abs=1e-12)
        assert bed["crest_level"] - bed["zero_plane_level"] == pytest.approx(summary["zero_plane_offset"] * 0.005,
                                                                             abs=1e-12)
    report = tmp_path / "report"
    proc = bedload("report", str(out), "--out", str(report))
    assert proc.returncode == 0, proc.stderr[-3000:]
    from coupling.tools.report import FIGURES

    for figure in FIGURES:
        assert (report / figure).stat().st_size > 10_000, figure
    assert "default" in (report / "report.md").read_text()


def check_S1_summary(s: dict, model: str, measured: float, steady: bool) -> None:
    """Case S1 (its spin-up, then ``measured`` s). Over the measured phase the
    x-momentum budget of the fluid column -- body force g sin(theta) h, bed shear, integrated
    particle force as the fluid equation applied it (DESIGN 3) -- with the tendency term
    included closes to 1e-3 (the discrete equations conserve momentum), and, if ``steady``,
    without it within 1 % of the body force (the flow is steady: its depth-integrated
    momentum changes by less than that)."""
    assert s["model"] == model
    assert s["sim_time"] == pytest.approx(measured, abs=1e-9)
    assert s["n_mobile"] > 20
    assert s["U_mean"] < s["U_mean_clear_water"]
    assert s["momentum_exchange_error"] <= 1e-10
    assert s["momentum_exchange"] == "two-way"
    assert s["momentum_exchange_max"] <= 1e-10 and s["momentum_exchange_cumulative"] <= 1e-10
    if model == "saltation":
        assert s["grain_contacts"] == 0
    else:
        assert s["grain_contacts"] > 0
    # The spin-up controller's own tolerance (supply.tolerance, coupling.config.case.SupplyConfig;
    # 10 % in case S1): the measured phase must carry the supply within it. The one allowed
    # exception is the controller's verdict that the flow cannot carry the supply (the
    # collision model at the flume conditions, see the README): then the transport must be
    # short of the target by more than the tolerance, or the verdict is wrong. Measured:
    # saltation q_s = 0.956 of the target (converged at 10 s, 136 grains). With the controller
    # aiming 25 % high (a deliberately wrong target) the saltation run ends capacity-limited
    # at 0.85 of the target and fails here; the former 0.3-3x range passed it.
    tolerance = load_case(ROOT / "cases" / "S1.toml").supply.tolerance
    assert tolerance == 0.1
    if s["spinup_capacity_limited"]:
        assert model == "collision"
        assert s["q_s"] < (1 - tolerance) * s["q_s_target"], s
    else:
        assert s["spinup_converged"], s
        assert abs(s["q_s"] / s["q_s_target"] - 1) <= tolerance, (s["q_s"], s["q_s_target"])
    budget = s["momentum_budget"]
    # the grains take momentum from the flow. How much depends on the bed: 45 % of the body
    # force on the settled bed, 18 % on the random dense default (both measured, case S1 seed 1,
    # the bed of issue 12 point 5); no published value fixes it, so only the sign is checked here
    # -- the accounting is the residual's below, the share against the engine's drag impulse is
    # the exchange invariant above
    assert budget["particles"] < 0.0
    assert abs(budget["residual"]) < 1e-3, budget
    if steady:
        assert abs(budget["steady_residual"]) < 0.01, budget


def test_short_run_of_case_S1_saltation(default_run):
    """S1 with the saltation model: the default run (the same case, see above), steady
    budget included."""
    check_S1_summary(default_run[1], "saltation", S1_MEASURED, steady=True)


def _batch_error(series: np.ndarray, batches: int = 8) -> float:
    """Standard error of the mean of a correlated series from batch means."""
    means = np.array([b.mean() for b in np.array_split(series, batches)])
    return float(means.std(ddof=1) / math.sqrt(batches))


#: one-sided 95 % point of Student's t with 7 degrees of freedom (8 batch means)
T_95_7DOF = 1.895


def equivalence(a: np.ndarray, b: np.ndarray, bound: float) -> tuple[bool, float, float]:
    """Two one-sided tests at 95 % that the means of the paired record series ``a`` and ``b``
    differ by less than ``bound``: |mean(b - a)| + t SE <= bound, SE the batch-means standard
    error of the difference series (8 batches). Returns (equivalent, difference, SE)."""
    difference = np.asarray(b) - np.asarray(a)
    se = _batch_error(difference)
    d = float(difference.mean())
    return abs(d) + T_95_7DOF * se <= bound, d, se


def _fixed_count_run(tmp_path, interval: float):
    case = Case(name=f"dt{interval:g}").replace(
        domain={"length_x": 0.1, "width": 0.03}, coupling={"interval": interval},
        supply={"initial_grains": 50, "control": False, "max_spinup": 0.5, "min_spinup": 0.0},
        run={"sim_time": 2.0, "seed": 11}, output={"profile_every": 0.02})
    summary = Run(case, tmp_path / f"run-{interval:g}", progress=False).execute()
    with h5py.File(tmp_path / f"run-{interval:g}" / "run.h5", "r") as h5:
        measured = h5["profiles/phase"][:] == 1
        q = h5["profiles/q_s"][:][measured]
        U = h5["profiles/U_mean"][:][measured]
    return summary, q, U


def test_halving_the_coupling_interval_is_equivalent_within_stated_bounds(tmp_path):
    """Same 50 grains (fixed count), same bed and seed, 2 s measured, coupling intervals of
    1 ms and 0.5 ms. Equivalence test (two one-sided tests at 95 %) on the paired 0.02 s
    records (same times in both runs; pairing removes the drift the two runs share while
    the flow adjusts to the grains, see ``equivalence``), with the bounds:

    - q_s: 5 % of q_s, half of the spin-up controller's tolerance (supply.tolerance = 10 %),
      so that the coupling interval cannot use up more than half of the accuracy to which
      the transport is set;
    - U_mean: 10 % of the grains' effect on the depth-mean velocity, U_clear - U_mean.

    Measured (seed 11, 2026-12-20, at the default E = 50 MPa): q_s +1.5 % (SE 0.46 %), U_mean
    +0.72 % (SE 0.17 %, 4.8 % of the grains' effect): both equivalent (at 5 MPa: q_s +2.0 %,
    SE 0.39 %; U_mean -0.26 %, SE 0.10 %); the SE are well below the bounds, so the test has the power to
    fail (a 6 % change of q_s fails it)."""
    s1, q1, U1 = _fixed_count_run(tmp_path, 1.0e-3)
    s2, q2, U2 = _fixed_count_run(tmp_path, 0.5e-3)
    assert s1["n_mobile"] == s2["n_mobile"] == 50
    assert q1.size == q2.size >= 90
    q_bound = 0.5 * Case().supply.tolerance * q1.mean()
    U_bound = 0.1 * (s1["U_mean_clear_water"] - U1.mean())
    assert U_bound > 0.005 * U1.mean()  # the grains slow the flow by more than 5 %
    q_ok, q_diff, q_se = equivalence(q1, q2, q_bound)
    U_ok, U_diff, U_se = equivalence(U1, U2, U_bound)
    assert q_se < q_bound / 3 and U_se < U_bound / 3, (q_se, q_bound, U_se, U_bound)
    assert q_ok, f"q_s differs by {q_diff:.3g} (SE {q_se:.3g}), bound {q_bound:.3g}"
    assert U_ok, f"U_mean differs by {U_diff:.3g} (SE {U_se:.3g}), bound {U_bound:.3g}"
