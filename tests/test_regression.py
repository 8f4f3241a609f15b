"""Regression of the cases S1 and H3 (shortened) against stored reference numbers.

Each case runs through ``coupling.driver.run.Run`` on the real LIGGGHTS with the saltation
model, shortened to a 1 s spin-up (controller on, ``supply.min_spinup = 0``) and 2 s of
measured phase, seed 1. Its summary numbers must agree with ``tests/reference/<case>.json``
within a bound taken from the measured seed-to-seed spread.

The bound. The same code gives the same numbers bit for bit (fixed seed), so any change of
the numbers comes from a change of the code. A change that only reorders floating-point
work moves the chaotic grain trajectories onto another realisation of the same statistics:
it changes the numbers by about the seed-to-seed spread, and must pass. A change of the
physics that moves a number by more than that must fail. With the spread s measured from
n = 4 seeds, a new single run falls within t s sqrt(1 + 1/n) of the seed-1 value of the
reference with 95 % probability (prediction interval, t = 3.182 the two-sided 95 % point of
Student's t with n - 1 = 3 degrees of freedom): bound = 3.182 * sqrt(1.25) * s = 3.558 s.
The spread and the bound of every number are stored in the JSON file.

The reference is rewritten only on request, from 4 runs of each case one after the other::

    PYTHONPATH=$PWD nice python -m pytest tests/test_regression.py --regenerate-reference

(about 8 runs of a minute or two each); otherwise a missing file is a failure.
"""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from coupling.config.case import Case, load_case
from coupling.driver.run import Run

ROOT = Path(__file__).resolve().parents[1]
REFERENCE_DIR = Path(__file__).resolve().parent / "reference"

SEEDS = (1, 2, 3, 4)
TEST_SEED = 1
SHORTENED = {"supply": {"min_spinup": 0.0, "max_spinup": 1.0}, "run": {"sim_time": 2.0}}
#: summary keys compared (scalars of the summary)
QUANTITIES = ("U_mean", "u_star_bed", "q_s", "n_mobile", "H_mean", "H_max", "n_hops")
#: Student's t, two-sided 95 %, 3 degrees of freedom (4 seeds), and the prediction factor
T_95_3DOF = 3.182
BOUND_FACTOR = T_95_3DOF * math.sqrt(1.0 + 1.0 / len(SEEDS))
REGENERATE = "PYTHONPATH=$PWD nice python -m pytest tests/test_regression.py --regenerate-reference"


def shortened_case(name: str, seed: int) -> Case:
    """The built-in case ``name`` with the saltation model, shortened, with seed ``seed``."""
    case = load_case(ROOT / "cases" / f"{name}.toml")
    return case.replace(particles={"model": "saltation"}, supply=SHORTENED["supply"],
                        run=dict(SHORTENED["run"], seed=seed))


def run_numbers(name: str, seed: int, out: Path) -> dict:
    summary = Run(shortened_case(name, seed), out, progress=False).execute()
    assert summary["stop_reason"] == "stop_time", summary["stop_reason"]
    return {key: float(summary[key]) for key in QUANTITIES}


def _commit() -> str:
    proc = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=ROOT)
    return proc.stdout.strip() if proc.returncode == 0 else "unknown"


def regenerate(name: str, tmp_path: Path) -> dict:
    """Run every seed of ``SEEDS`` one after the other and write the reference file."""
    runs = {seed: run_numbers(name, seed, tmp_path / f"{name}-seed{seed}") for seed in SEEDS}
    quantities = {}
    for key in QUANTITIES:
        values = np.array([runs[seed][key] for seed in SEEDS])
        spread = float(values.std(ddof=1))
        quantities[key] = {"reference": runs[TEST_SEED][key], "per_seed": values.tolist(),
                           "mean": float(values.mean()), "spread": spread, "bound": BOUND_FACTOR * spread}
    reference = {
        "case": name, "model": "saltation", "shortened": SHORTENED, "test_seed": TEST_SEED, "seeds": list(SEEDS),
        "bound_rule": f"bound = t(0.975, 3 dof) sqrt(1 + 1/4) spread = {BOUND_FACTOR:.4f} x spread, spread = "
                      "sample standard deviation (ddof = 1) of the 4 seeds: the 95 % prediction interval of one "
                      "new run",
        "commit": _commit(), "regenerate": REGENERATE, "quantities": quantities,
    }
    REFERENCE_DIR.mkdir(exist_ok=True)
    (REFERENCE_DIR / f"{name}.json").write_text(json.dumps(reference, indent=2) + "\n")
    return reference


def compare(numbers: dict, reference: dict) -> list[str]:
    """The numbers outside their bound, one line each (empty: all within)."""
    bad = []
    for key, ref in reference["quantities"].items():
        diff = numbers[key] - ref["reference"]
        if not abs(diff) <= ref["bound"]:
            bad.append(f"{key} = {numbers[key]:.6g}, reference {ref['reference']:.6g}: differs by {diff:+.3g}, "
                       f"bound {ref['bound']:.3g} (seed-to-seed spread {ref['spread']:.3g})")
    return bad


@pytest.mark.slow
@pytest.mark.parametrize("name", ["S1", "H3"])
def test_shortened_case_agrees_with_its_reference(name, tmp_path, regenerate_reference):
    path = REFERENCE_DIR / f"{name}.json"
    if regenerate_reference:
        reference = regenerate(name, tmp_path)
        numbers = {key: reference["quantities"][key]["reference"] for key in QUANTITIES}
    else:
        assert path.is_file(), f"no reference {path}; create it with: {REGENERATE}"
        reference = json.loads(path.read_text())
        assert reference["shortened"] == SHORTENED and reference["test_seed"] == TEST_SEED, \
            f"{path} was made for another shortened case; regenerate it: {REGENERATE}"
        assert set(reference["quantities"]) == set(QUANTITIES)
        numbers = run_numbers(name, TEST_SEED, tmp_path / name)
    # The reference must be able to tell a change: every spread is well below the value
    # itself (U_mean, q_s, H to a few per cent), so the bound is not a blanket.
    for key in ("U_mean", "q_s", "H_mean"):
        q = reference["quantities"][key]
        assert q["bound"] < 0.25 * abs(q["reference"]), (key, q)
    bad = compare(numbers, reference)
    assert not bad, "\n".join(bad)
