"""Regression of the cases S1 and H3 (shortened) against stored reference numbers.

Each case runs through ``coupling.driver.run.Run`` on the real LIGGGHTS with the saltation
model, shortened to a 1 s spin-up (controller on, ``supply.min_spinup = 0``) and 2 s of
measured phase, seed 1. Its summary numbers must agree with the mean of the reference runs in
``tests/reference/<case>.json`` within a bound taken from the measured seed-to-seed spread.

The bound. The same code gives the same numbers bit for bit (fixed seed), so any change of
the numbers comes from a change of the code. A change that only reorders floating-point
work moves the chaotic grain trajectories onto another realisation of the same statistics:
it changes the numbers by about the seed-to-seed spread, and must pass. A change of the
physics that moves a number by more than that must fail. With the spread s measured from
n = 8 seeds, a new single run falls within t s sqrt(1 + 1/n) of the mean of those n runs
with probability 1 - a (prediction interval, t the two-sided 1 - a point of Student's t with
n - 1 = 7 degrees of freedom). (Against the seed-1 value alone, itself one run, the
difference of two runs would need t s sqrt(2); the comparison is with the mean.) The suite makes 14 such comparisons (2 cases,
7 numbers), so a is set for the family: 1 - a = 0.95^(1/14) (Sidak), and a change that only
reorders floating-point work passes all 14 with 95 % probability: t = 4.280, bound = 4.280 *
sqrt(1.125) * s = 4.539 s. (Until 2026-12-21 each comparison had its own 95 % from 4 seeds,
3.558 s: a reordering then failed one of the 14 with a probability of about one half, and did:
the compiled kernels moved H3's H_max by 4.5 spreads.) The spread and the bound of every
number are stored in the JSON file.

The reference is rewritten only on request, from 8 runs of each case one after the other::

    PYTHONPATH=$PWD nice python -m pytest tests/test_regression.py --regenerate-reference

(about 16 runs of a minute or two each); otherwise a missing file is a failure.
"""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from scipy import stats

from coupling.config.case import Case, load_case
from coupling.driver.run import Run

ROOT = Path(__file__).resolve().parents[1]
REFERENCE_DIR = Path(__file__).resolve().parent / "reference"

SEEDS = (1, 2, 3, 4, 5, 6, 7, 8)
TEST_SEED = 1
SHORTENED = {"supply": {"min_spinup": 0.0, "max_spinup": 1.0}, "run": {"sim_time": 2.0}}
#: summary keys compared (scalars of the summary)
QUANTITIES = ("U_mean", "u_star_bed", "q_s", "n_mobile", "H_mean", "H_max", "n_hops")
CASES = ("S1", "H3")
#: comparisons the suite makes, and the level of each that gives the family 95 % (Sidak)
COMPARISONS = len(CASES) * len(QUANTITIES)
LEVEL = 0.95 ** (1.0 / COMPARISONS)
#: Student's t at that level (two-sided), len(SEEDS) - 1 degrees of freedom, and the
#: prediction factor of one new run
T_FAMILY = float(stats.t.ppf(0.5 + 0.5 * LEVEL, len(SEEDS) - 1))
BOUND_FACTOR = T_FAMILY * math.sqrt(1.0 + 1.0 / len(SEEDS))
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
        "bound_rule": f"|run - mean| <= bound = t(0.5 + {LEVEL:.6f}/2, {len(SEEDS) - 1} dof) sqrt(1 + "
                      f"1/{len(SEEDS)}) spread = {BOUND_FACTOR:.4f} x spread, mean and spread = sample mean and "
                      f"standard deviation (ddof = 1) of the {len(SEEDS)} seeds: the prediction interval of one "
                      f"new run at the level that gives the suite's {COMPARISONS} comparisons 95 % together (Sidak)",
        "commit": _commit(), "regenerate": REGENERATE, "quantities": quantities,
    }
    REFERENCE_DIR.mkdir(exist_ok=True)
    (REFERENCE_DIR / f"{name}.json").write_text(json.dumps(reference, indent=2) + "\n")
    return reference


def compare(numbers: dict, reference: dict) -> list[str]:
    """The numbers outside their bound, one line each (empty: all within)."""
    bad = []
    for key, ref in reference["quantities"].items():
        diff = numbers[key] - ref["mean"]
        if not abs(diff) <= ref["bound"]:
            bad.append(f"{key} = {numbers[key]:.6g}, reference mean {ref['mean']:.6g} of {len(ref['per_seed'])} "
                       f"seeds: differs by {diff:+.3g}, bound {ref['bound']:.3g} (seed-to-seed spread "
                       f"{ref['spread']:.3g})")
    return bad


@pytest.mark.slow
@pytest.mark.parametrize("name", CASES)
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
        assert reference["seeds"] == list(SEEDS), f"{path} was made from other seeds; regenerate it: {REGENERATE}"
        for key, q in reference["quantities"].items():  # the stored bound is this module's rule
            assert q["bound"] == pytest.approx(BOUND_FACTOR * q["spread"], rel=1e-12), (key, q)
        assert set(reference["quantities"]) == set(QUANTITIES)
        numbers = run_numbers(name, TEST_SEED, tmp_path / name)
    # The reference must be able to tell a change: every spread is well below the value
    # itself (U_mean, q_s, H to a few per cent), so the bound is not a blanket.
    for key in ("U_mean", "q_s", "H_mean"):
        q = reference["quantities"][key]
        assert q["bound"] < 0.25 * abs(q["reference"]), (key, q)
    bad = compare(numbers, reference)
    assert not bad, "\n".join(bad)
