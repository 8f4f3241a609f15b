"""Whole runs: the default command, the report on it, S1 in both models, the HDF5 file,
and coupling-interval independence (real LIGGGHTS throughout)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from coupling.config.case import Case
from coupling.driver.run import Run

ROOT = Path(__file__).resolve().parents[1]


def bedload(*args, timeout=900):
    return subprocess.run([sys.executable, "-m", "coupling", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=timeout)


def test_default_run_then_report(tmp_path):
    """`bedload run` of the default case (shortened measured phase) writes the run directory
    and the summary; `bedload report` on it writes every figure."""
    out = tmp_path / "run"
    proc = bedload("run", "--sim-time", "0.5", "--out", str(out), "--json", "--no-progress")
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    for key in ("case", "model", "sim_time", "n_mobile", "U_mean", "u_star", "shields", "q_s", "q_s_target",
                "H_mean", "H_max", "grain_contacts", "wall_time"):
        assert key in summary
    assert summary["case"] == "default" and summary["model"] == "saltation"
    assert summary["sim_time"] == pytest.approx(0.5, abs=1e-9)
    assert json.loads((out / "summary.json").read_text()) == summary
    for name in ("run.h5", "run.log", "liggghts.log", "journal.in"):
        assert (out / name).is_file()
    with h5py.File(out / "run.h5", "r") as h5:
        case = json.loads(h5.attrs["case"])
        assert case == Case().replace(**{k: v for k, v in case.items() if k != "name"}).to_dict() | {
            "name": "default"}
        assert h5["profiles/U"].shape[1] == case["grid"]["ny"]
        assert np.all(np.diff(h5["profiles/time"][:]) > 0)
        assert "statistics/u_p" in h5 and "snapshots/particles" in h5
    report = tmp_path / "report"
    proc = bedload("report", str(out), "--out", str(report))
    assert proc.returncode == 0, proc.stderr[-3000:]
    from coupling.tools.report import FIGURES

    for figure in FIGURES:
        assert (report / figure).stat().st_size > 10_000, figure
    assert "default" in (report / "report.md").read_text()


@pytest.mark.parametrize("model", ["saltation", "collision"])
def test_short_run_of_case_S1(tmp_path, model):
    """Case S1 (10 s or more of spin-up, then 8 s measured). Over the measured phase the
    x-momentum budget of the fluid column -- body force g sin(theta) h, bed shear, integrated
    particle force F_x/(rho(1-C)) -- closes within 1 % of the body force (the flow is steady:
    its depth-integrated momentum changes by less than that), and with the tendency term
    included it closes to 1e-3 (the discrete equations conserve momentum)."""
    out = tmp_path / model
    proc = bedload("run", "S1", "--model", model, "--sim-time", "8", "--out", str(out), "--json",
                   "--no-progress")
    assert proc.returncode == 0, proc.stderr[-3000:]
    s = json.loads(proc.stdout.strip().splitlines()[-1])
    assert s["case"] == "S1" and s["model"] == model
    assert s["n_mobile"] > 20
    assert s["U_mean"] < s["U_mean_clear_water"]
    assert s["momentum_exchange_error"] <= 1e-10
    if model == "saltation":
        assert s["grain_contacts"] == 0
    else:
        assert s["grain_contacts"] > 0
    assert 0.3 * s["q_s_target"] < s["q_s"] < 3 * s["q_s_target"]
    budget = s["momentum_budget"]
    assert budget["particles"] < -0.2 * budget["body"]  # the grains carry a good part of the shear
    assert abs(budget["residual"]) < 1e-3, budget
    assert abs(budget["steady_residual"]) < 0.01, budget


def _batch_error(series: np.ndarray, batches: int = 8) -> float:
    """Standard error of the mean of a correlated series from batch means."""
    means = np.array([b.mean() for b in np.array_split(series, batches)])
    return float(means.std(ddof=1) / math.sqrt(batches))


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


def test_halving_the_coupling_interval_changes_results_less_than_the_sampling_error(tmp_path):
    """Same grains (50, fixed count), same seed, 2 s measured; the differences of q_s and
    U_mean between intervals of 1 ms and 0.5 ms are below 3 combined standard errors
    (batch means of the 0.02 s records), i.e. not significant."""
    s1, q1, U1 = _fixed_count_run(tmp_path, 1.0e-3)
    s2, q2, U2 = _fixed_count_run(tmp_path, 0.5e-3)
    assert s1["n_mobile"] == s2["n_mobile"] == 50
    q_err = math.hypot(_batch_error(q1), _batch_error(q2))
    U_err = math.hypot(_batch_error(U1), _batch_error(U2))
    assert abs(q1.mean() - q2.mean()) < 3 * q_err, (q1.mean(), q2.mean(), q_err)
    assert abs(U1.mean() - U2.mean()) < 3 * U_err + 1e-3 * U1.mean(), (U1.mean(), U2.mean(), U_err)
    # the test can tell a real difference: the sampling errors are a few per cent at most
    assert q_err < 0.1 * q1.mean() and U_err < 0.02 * U1.mean()
