"""Contact-stiffness insensitivity (DESIGN 4.3, issue 12 point 6): each case and model run at
the default Young's modulus E and at 10 E, and q_s, U_mean and H_mean compared by an
equivalence test with bound +-3 %.

10 E shortens the Hertz contact time by 10^(2/5) = 2.51; the DEM step is shortened by as much
(``coupling.driver.guards.stiffened``), so the steps per contact hold. Both runs of a pair
have the same seed (the same bed, the same first grains, the same stream of turbulent
fluctuations: common random numbers), and their difference is judged with the batch-means
standard errors of both (``<key>_stderr`` of the summary), as if they were independent
(conservative when they are correlated): the relative difference (10 E - E)/E and its
90 % interval (two one-sided tests at 5 %, Student's t with the batches of the shorter
series minus one degrees of freedom; ``coupling.driver.uncertainty.relative_difference_interval``).
A quantity is equivalent when the whole interval lies inside +-3 %, not equivalent when the
whole interval lies beyond +3 % or -3 %, and ``unresolved`` when the interval crosses the
bound (run longer).

Usage (the full form, for a long run; about 2 x 4 x (spin-up + 20 s) of simulated time)::

    PYTHONPATH=$PWD python scripts/stiffness_check.py --out runs/stiffness

and a shortened form, e.g. ``--cases S1 --models saltation --sim-time 2 --spinup 0.5
--grains 135`` (spin-up without control, a fixed grain count). Prints a Markdown table and
writes ``stiffness.json`` into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from coupling.config.case import Case, load_case  # noqa: E402
from coupling.driver.guards import stiffened  # noqa: E402
from coupling.driver.run import Run  # noqa: E402
from coupling.driver.uncertainty import relative_difference_interval  # noqa: E402

QUANTITIES = ("q_s", "U_mean", "H_mean")
BOUND = 0.03  # the equivalence bound of issue 12 point 6, relative
CONFIDENCE = 0.90
FACTOR = 10.0


def shortened(case: Case, sim_time: float | None, spinup: float | None, grains: int | None) -> Case:
    """``case`` with a measured phase of ``sim_time`` s, a spin-up of ``spinup`` s and, when
    ``grains`` is given, that many mobile grains throughout (no supply control)."""
    changes: dict = {}
    if sim_time is not None:
        changes["run"] = {"sim_time": sim_time}
    supply: dict = {}
    if spinup is not None:
        supply.update(min_spinup=0.0, max_spinup=spinup)
    if grains is not None:
        supply.update(initial_grains=grains, control=False)
    if supply:
        changes["supply"] = supply
    return case.replace(**changes) if changes else case


def compare(base: dict, stiff: dict, bound: float = BOUND) -> list[dict]:
    """One row per quantity of ``QUANTITIES``: both values, the relative difference and its
    interval, and the verdict (``equivalent``: inside +-bound; ``not equivalent``: wholly
    beyond it; ``unresolved``: the interval crosses the bound, or a standard error is
    missing)."""
    rows = []
    for key in QUANTITIES:
        a, b = base.get(key), stiff.get(key)
        se_a, se_b = base.get(f"{key}_stderr"), stiff.get(f"{key}_stderr")
        batches = [s.get("batch_means", {}).get(key, {}).get("batches", 0) for s in (base, stiff)]
        row = {"quantity": key, "E": a, "10E": b, "E_stderr": se_a, "10E_stderr": se_b}
        if None in (a, b, se_a, se_b) or min(batches) < 2:
            row.update(difference=None, low=None, high=None, verdict="unresolved")
        else:
            diff, low, high = relative_difference_interval(a, se_a, b, se_b, min(batches) - 1, CONFIDENCE)
            verdict = ("equivalent" if -bound < low and high < bound
                       else "not equivalent" if low >= bound or high <= -bound else "unresolved")
            row.update(difference=diff, low=low, high=high, verdict=verdict)
        rows.append(row)
    return rows


def run_pair(case: Case, out: Path, factor: float = FACTOR, progress: bool = False) -> dict:
    """Run ``case`` at its E and at ``factor`` E into ``out/E`` and ``out/10E``; the two
    summaries and the comparison. (With ``--base-factor F`` the script passes a case
    already stiffened F times: a candidate default checked against ``factor`` times itself.)"""
    summaries = {}
    for label, variant in (("E", case), ("10E", stiffened(case, factor))):
        summary = Run(variant, out / label, progress=progress, force=True).execute()
        if summary.get("stop_reason") != "stop_time":
            raise RuntimeError(f"{variant.name} at {label} stopped: {summary.get('stop_reason')}")
        summaries[label] = summary
    return {"case": case.name, "model": case.particles.model, "youngs_modulus": case.particles.youngs_modulus,
            "timesteps": [case.dem.timestep, stiffened(case, factor).dem.timestep],
            "summaries": {k: {q: v.get(q) for q in ("q_s", "U_mean", "H_mean", "n_mobile", "q_s_stderr",
                                                    "U_mean_stderr", "H_mean_stderr", "sim_time", "wall_time")}
                          for k, v in summaries.items()},
            "rows": compare(summaries["E"], summaries["10E"])}


def _fmt(value, spec: str) -> str:
    return "-" if value is None or (isinstance(value, float) and not math.isfinite(value)) else format(value, spec)


def table(results: list[dict]) -> str:
    lines = ["| case | model | quantity | E | 10 E | (10E - E)/E | 90 % interval | verdict (+-3 %) |",
             "|---|---|---|---|---|---|---|---|"]
    for r in results:
        for row in r["rows"]:
            interval = (f"[{_fmt(100 * row['low'], '+.2f')}, {_fmt(100 * row['high'], '+.2f')}] %"
                        if row["low"] is not None else "-")
            lines.append(f"| {r['case']} (E = {r['youngs_modulus']:.3g} Pa) | {r['model']} | {row['quantity']} | {_fmt(row['E'], '.4g')} "
                         f"+- {_fmt(row['E_stderr'], '.2g')} | {_fmt(row['10E'], '.4g')} +- {_fmt(row['10E_stderr'], '.2g')} "
                         f"| {_fmt(None if row['difference'] is None else 100 * row['difference'], '+.2f')} % "
                         f"| {interval} | {row['verdict']} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, type=Path)
    parser.add_argument("--cases", nargs="+", default=["S1", "H3"])
    parser.add_argument("--models", nargs="+", default=["saltation", "collision"])
    parser.add_argument("--sim-time", type=float, default=None, help="measured phase [s] (default: the case's)")
    parser.add_argument("--spinup", type=float, default=None, help="spin-up [s] (default: the case's)")
    parser.add_argument("--grains", type=int, default=None, help="fixed mobile-grain count (no supply control)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--factor", type=float, default=FACTOR)
    parser.add_argument("--base-factor", type=float, default=1.0,
                        help="run the pair at F E and F factor E (a candidate default E' = F E checked "
                             "against factor E'; the DEM step shortened as by coupling.driver.guards.stiffened)")
    args = parser.parse_args(argv)
    results = []
    for name in args.cases:
        for model in args.models:
            case = load_case(ROOT / "cases" / f"{name}.toml").replace(particles={"model": model},
                                                                      run={"seed": args.seed})
            case = shortened(case, args.sim_time, args.spinup, args.grains)
            if args.base_factor != 1.0:
                case = stiffened(case, args.base_factor)
            results.append(run_pair(case, args.out / f"{name}-{model}", args.factor))
            print(table(results[-1:]), flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "stiffness.json").write_text(json.dumps(results, indent=2))
    print()
    print(table(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
