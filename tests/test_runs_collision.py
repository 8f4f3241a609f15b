"""Case S1 with the collision model, a whole run on the real LIGGGHTS. In its own module, apart
from the other S1 runs of tests/test_runs.py, so that the long runs of the suite can go to
different pytest-xdist workers (they are scheduled a module at a time, ``--dist loadfile``)."""

from __future__ import annotations

import json

from coupling.config.case import load_case
from coupling.driver.run import Run
from tests.test_runs import ROOT, S1_COLLISION_MEASURED, S1_COLLISION_MIN_SPINUP, check_S1_summary


def test_short_run_of_case_S1_collision(tmp_path):
    """S1 with the collision model: the verdict of the spin-up, contacts, the exchange and the
    discrete budget, over a 2 s measured phase after a spin-up of at least 3 s (the case's own
    least spin-up is 10 s: ``S1_COLLISION_MIN_SPINUP``). The steady budget is not judged here:
    2 s after the count is frozen the flow still adjusts (see S1_MEASURED). It is judged for the
    collision model in a dense, erodible two-way run (tests/test_erodible_two_way.py) and for the
    fixed bed in the saltation run; the budget's terms do not depend on the grain model."""
    case = load_case(ROOT / "cases" / "S1.toml").replace(
        particles={"model": "collision"}, supply={"min_spinup": S1_COLLISION_MIN_SPINUP},
        run={"sim_time": S1_COLLISION_MEASURED})
    out = tmp_path / "collision"
    s = Run(case, out, progress=False).execute()
    assert json.loads((out / "summary.json").read_text()) == s
    assert s["case"] == "S1"
    assert s["spinup_time"] >= S1_COLLISION_MIN_SPINUP
    check_S1_summary(s, "collision", S1_COLLISION_MEASURED, steady=False)
