"""``bedload bench --quick --json`` runs to completion and reports every figure.

The benchmark itself lives outside the test suite; this only guards its machinery (a
tiny configuration, a few seconds). Timings are not asserted: the machine is shared.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from coupling.kernels import native

ROOT = Path(__file__).resolve().parents[1]

REQUIRED = ("dem_grain_steps_per_s", "coupled_over_dem", "time_split", "ranks_speedup", "scaling",
            "two_way_erodible", "coupled_over_dem_max", "peak_memory_mib", "machine")


@pytest.mark.skipif(shutil.which("mpirun") is None, reason="the 2-rank speed-up needs mpirun")
def test_quick_bench_prints_the_figures_as_json(tmp_path):
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1", PYTHONPATH=str(ROOT), TMPDIR=str(tmp_path))
    done = subprocess.run([sys.executable, "-m", "coupling", "bench", "--quick", "--json", "--repeat", "2"],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    # every worker's rank removed the directory it made (rank 1's were left until 2026-12-21)
    assert not sorted(tmp_path.glob("bedload-bench*")), sorted(tmp_path.iterdir())
    result = json.loads(done.stdout)  # one JSON object, nothing else on standard output
    for key in REQUIRED:
        assert key in result, key
    assert result["quick"] is True
    assert result["kernels"] == native.kernels()  # the loops the bench's workers ran
    assert set(result["time_split"]) >= {"dem", "exchange", "fluid", "statistics", "output"}
    assert sum(result["time_split"].values()) == pytest.approx(1.0, abs=1e-6)
    assert len(result["scaling"]) >= 2
    assert all(p["grains"] > 0 and p["coupled_us_per_grain_step"] > 0 for p in result["scaling"])
    erodible = result["two_way_erodible"]  # the two-way erodible point of issue 11
    assert erodible["flow"] == "kepsilon" and erodible["drag_law"] == "di_felice"
    assert erodible["grains"] > erodible["mobile_grains"] > 0 and erodible["coupled_us_per_grain_step"] > 0
    points = [result["coupled_over_dem"], erodible["coupled_over_dem"]] + [p["coupled_over_dem"] for p in result["scaling"]]
    assert result["coupled_over_dem_max"] == max(points)
    assert result["ranks"]["ranks"] == 2
    assert result["peak_memory_mib"] > 0
    assert result["machine"]["nproc"] >= 1 and len(result["machine"]["load_average"]) == 3
    # --repeat 2: every point ran twice and reports the run of the lower ratio, the lower median
    assert result["repeat"] == 2
    for point in [result, erodible] + result["scaling"]:
        assert len(point["coupled_over_dem_repeats"]) == 2
        assert point["coupled_over_dem"] == min(point["coupled_over_dem_repeats"])
    # the 2-rank point: the median over every pair of turns of both rounds, each round's beside it
    rk = result["ranks"]
    assert rk["method"] == "turns"
    pairs = rk["coupled_speedup_pairs"]
    assert len(pairs) == 2 and all(len(r) == 4 for r in pairs)  # the quick plan's 4 pairs of blocks
    assert rk["coupled_speedup"] == pytest.approx(float(np.median(pairs[0] + pairs[1])), rel=1e-12)
    assert rk["coupled_speedup_repeats"] == pytest.approx([float(np.median(r)) for r in pairs], rel=1e-12)
    assert rk["coupled_speedup_ci95"][0] <= rk["coupled_speedup"] <= rk["coupled_speedup_ci95"][1]
    # the workers took turns: no two pairs of blocks overlap, in the order A B B A A B B A
    for spans in rk["turn_spans"]:
        turns = sorted([(*span, "serial", k) for k, span in enumerate(spans["serial"])]
                       + [(*span, "parallel", k) for k, span in enumerate(spans["parallel"])])
        assert all(a[1] <= b[0] for a, b in zip(turns, turns[1:])), turns
        assert [t[2:] for t in turns] == [(role, k) for k in range(4) for role in
                                          (("serial", "parallel") if k % 2 == 0 else ("parallel", "serial"))]


def test_median_run_keeps_a_runs_figures_together():
    """The point reported of repeated runs is one run, the one of median ratio (three runs: the
    middle one; four: the second lowest), with every run's ratio in the order run."""
    from coupling.tools.bench import median_run

    runs = [{"coupled_over_dem": v, "exchange": e} for v, e in ((1.3, 0.3), (1.1, 0.1), (1.2, 0.2))]
    chosen = median_run(runs)
    assert chosen["coupled_over_dem"] == 1.2 and chosen["exchange"] == 0.2
    assert chosen["coupled_over_dem_repeats"] == [1.3, 1.1, 1.2]
    four = runs + [{"coupled_over_dem": 1.0, "exchange": 0.0}]
    assert median_run(four)["exchange"] == 0.1
    assert "coupled_over_dem_repeats" not in runs[2]  # the runs themselves are left as they were


def test_bench_refuses_a_repeat_below_one():
    done = subprocess.run([sys.executable, "-m", "coupling", "bench", "--quick", "--repeat", "0"], cwd=ROOT,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True, text=True, timeout=60)
    assert done.returncode != 0
    assert "--repeat 0 is not allowed: must be an integer >= 1" in done.stderr
    assert "Traceback" not in done.stderr


def test_dem_alone_replays_the_coupled_blocks_trajectory(tmp_path):
    """The DEM-alone block of ``measure`` advances the same grains as the coupled block: put
    back in the state the coupled block started from, under the drag forces it wrote, the
    engine alone ends where the coupled run ended.

    The two differ only by the tangential contact history, which ``EngineState`` does not
    keep. Bound: a mean deviation of 1e-3 d (5 um), a fraction of a Hertz overlap of these
    grains (measured on 2026-12-20: 0.05 um after 10 intervals over which the grains moved
    8.3 mm). With the drag of the block's start held fixed instead (as the DEM-alone blocks
    held the last drag before), the grains end 750 um away on average, so the test tells
    the two apart.
    """
    from coupling.coupler.coupler import Coupler
    from coupling.engine.bed import MOBILE_TYPE
    from coupling.engine.liggghts import Liggghts
    from coupling.tools.bench import EngineState, by_id, quick_case, replay

    case = quick_case()
    d = case.particles.diameter
    with Liggghts(tmp_path / "liggghts.log") as lmp, Coupler(case, lmp) as c:
        c.add_grains(60)
        for _ in range(20):
            c.step()
        start = EngineState(lmp)
        forces = []
        for _ in range(10):
            c.step()
            forces.append(by_id(lmp, lmp.fix_array("drag")))
        coupled_end = by_id(lmp, lmp.atom_array("x"))
        mobile = by_id(lmp, lmp.atom_array("type")) == MOBILE_TYPE

        assert replay(c, start, forces) > 0.0  # as measure's DEM-alone block
        replayed = by_id(lmp, lmp.atom_array("x"))
        start.restore(lmp)  # the counterfactual: the drag of the block's start held throughout
        c.dem.run(0, setup=True)
        for _ in forces:
            c.dem.run(c.n_steps)
        held = by_id(lmp, lmp.atom_array("x"))
    moved = np.linalg.norm(coupled_end - start.tables["x"], axis=1)[mobile].mean()
    assert mobile.sum() >= 50 and moved > 100 * 1e-3 * d  # the grains went somewhere
    assert np.linalg.norm(replayed - coupled_end, axis=1)[mobile].mean() < 1e-3 * d
    assert np.linalg.norm(held - coupled_end, axis=1)[mobile].mean() > 10 * 1e-3 * d


def test_small_points_run_the_work_of_ten_thousand_grains():
    """The full plan's scaling and erodible points: 0.12 s of simulated time from 10 000
    grains up, 0.12 s x 10 000 / n below (1.2 s at 1 000 grains, 0.48 s at 2 500); the quick
    plan keeps its 0.01 s for every point."""
    from coupling.tools.bench import FULL, QUICK, point_time

    for n, expected in ((1_000, 1.2), (2_500, 0.48), (10_000, 0.12), (50_000, 0.12)):
        assert point_time(FULL, n) == pytest.approx(expected, rel=1e-12), n
    assert point_time(QUICK, 300) == 0.01


def test_a_worker_spec_can_set_the_overlap():
    """``overlap`` in a worker's spec sets run.overlap (to measure a point both ways); without
    it the case's own setting (off by default) holds."""
    from coupling.tools.bench import _case_from_spec

    assert _case_from_spec({"kind": "quick"}).run.overlap is False
    assert _case_from_spec({"kind": "quick", "overlap": True}).run.overlap is True
    assert _case_from_spec({"kind": "quick", "overlap": False}).run.overlap is False
    with pytest.raises(ValueError, match="overlap = 'yes' is not allowed"):
        _case_from_spec({"kind": "quick", "overlap": "yes"})


def test_the_median_interval_is_the_order_statistics_of_the_binomial_table():
    """The 95 % interval of a median of n draws: x_(2)..x_(9) for n = 10, x_(6)..x_(15) for
    n = 20, x_(1)..x_(6) for n = 6 (coverage 1 - 2/64 = 96.9 %), none for n = 5 (the widest,
    x_(1)..x_(5), covers 1 - 2/32 = 93.8 %): the table of Conover, Practical Nonparametric
    Statistics (binomial, p = 1/2), and the coverage written out for the small n."""
    from coupling.tools.bench import median_interval

    rng = np.random.default_rng(3)
    for n, (lo, hi) in ((10, (2, 9)), (20, (6, 15)), (6, (1, 6))):
        x = rng.permutation(np.arange(1.0, n + 1))  # x_(i) = i
        assert median_interval(list(x)) == [lo, hi], n
    assert median_interval([1.0, 2.0, 3.0, 4.0, 5.0]) is None
    assert 1 - 2 / 2**6 >= 0.95 > 1 - 2 / 2**5


def test_a_worker_pair_refuses_an_unknown_role():
    from coupling.tools.bench import worker_main

    with pytest.raises(ValueError, match="role = 'both' is not allowed"):
        worker_main(['{"kind": "quick", "sim_time": 0.01, "blocks": 1, "turns": "/nonexistent", "role": "both"}'])
