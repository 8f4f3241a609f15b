"""The physics preset and the immersed contacts (issue 12 points 1 and 2, DESIGN 4.1, 4.3).

- the immersed restitution e = e_dry exp(-35/St) of Legendre, Daniel & Guiraud (2006) at the
  values of its published master curve, and a case's restitution from its characteristic
  impact Stokes number, computed here by hand;
- ``[physics] preset = "reference"``: the reference paper's settings, refused when a case
  file contradicts them; a run with the preset is the same run, bit for bit, as one with the
  settings written out (real LIGGGHTS, a short run);
- the reference preset reproduces the S1 numbers of the model before the streamwise weight
  (``git show b83d5c9:tests/reference/S1.json``) within their stated bound (slow).
"""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from coupling.config.case import case_from_dict, load_case
from coupling.config.sediment import (GLASS_DRY_RESTITUTION, IMMERSED_GLASS_FRICTION, immersed_restitution,
                                      restitution_check)
from coupling.config.settings import ConfigError, ParticleConfig

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("stokes, ratio", [
    # e / e_dry = exp(-35/St), written out: Legendre et al. 2006
    (10.0, math.exp(-3.5)),     # 0.030: no rebound below St ~ 10 (Joseph et al. 2001, Gondret et al. 2002)
    (35.0, math.exp(-1.0)),     # 0.368
    (100.0, math.exp(-0.35)),   # 0.705
    (500.0, math.exp(-0.07)),   # 0.932: the dry value above St ~ 500 (Joseph et al. 2001)
])
def test_immersed_restitution_on_the_published_master_curve(stokes, ratio):
    """The correlation at four Stokes numbers, to round-off (rel 1e-12); a scale of 30
    instead of 35 in ``IMMERSED_STOKES_SCALE`` moves e/e_dry by 5 % at St = 35 and fails."""
    assert immersed_restitution(stokes, 0.97) / 0.97 == pytest.approx(ratio, rel=1e-12)
    assert immersed_restitution(stokes, 1.0) == pytest.approx(ratio, rel=1e-12)


def test_immersed_restitution_bounds_of_the_measurements():
    """Joseph et al. (2001): no rebound below St ~ 10, the dry value above St ~ 500."""
    assert immersed_restitution(5.0, 0.97) < 0.01
    assert immersed_restitution(2000.0, 0.97) > 0.95 * 0.97


#: Joseph & Hunt (2004), p. 78: dry impacts in air of 12.7 mm glass spheres on Zerodur, as transcribed in
#: svenviktorjonsson/rigid-body-collisions research/documented-materials/build_catalog.py
JOSEPH_HUNT_DRY_GLASS_RESTITUTION = (0.97, 0.02)
JOSEPH_HUNT_DRY_GLASS_FRICTION = (0.106, 0.008)


def test_contact_defaults_against_the_published_glass_measurements():
    """The defaults against Joseph & Hunt's dry glass measurement: e_dry inside e_n = 0.97 +- 0.02,
    and the immersed friction no higher than the dry mu = 0.106 +- 0.008 (their abstract: a fluid
    lowers the friction, drastically for smooth surfaces, to about the dry value for rough ones).
    e_dry = 0.90, or mu = 0.15 (the value Biegert et al. 2017 attribute to Joseph & Hunt), fails."""
    e, de = JOSEPH_HUNT_DRY_GLASS_RESTITUTION
    mu, dmu = JOSEPH_HUNT_DRY_GLASS_FRICTION
    assert abs(GLASS_DRY_RESTITUTION - e) <= de
    assert 0.0 < IMMERSED_GLASS_FRICTION <= mu + dmu
    p = ParticleConfig()
    assert (p.dry_restitution, p.friction) == (GLASS_DRY_RESTITUTION, IMMERSED_GLASS_FRICTION)


def test_case_restitution_from_the_characteristic_impact_by_hand():
    """S1 and H3: v_n = 2 u*, St = sigma v_n d / (9 rho nu), e = 0.97 exp(-35/St), by hand
    (rel 1e-12). An impact speed of 1 u* (St halved) gives e 0.761 in S1 and fails."""
    for name, slope, depth in (("S1", 0.03, 0.0385), ("H3", 0.05, 0.0504)):
        case = load_case(ROOT / "cases" / f"{name}.toml")
        u_star = math.sqrt(9.81 * depth * slope)
        stokes = 2600.0 * 2.0 * u_star * 0.005 / (9.0 * 1000.0 * 1.0e-6)
        assert case.impact_stokes_estimate == pytest.approx(stokes, rel=1e-12)
        assert case.contact_restitution == pytest.approx(0.97 * math.exp(-35.0 / stokes), rel=1e-12)
        assert case.particles.friction == 0.10
    # S1: St = 307.5, e = 0.866; a case's own e is used as it is
    assert load_case(ROOT / "cases" / "S1.toml").replace(particles={"restitution": 0.6}).contact_restitution == 0.6


def test_restitution_check_flags_a_measured_impact_stokes_number_far_from_the_estimate():
    """The run's check: e implied by the measured median St against the e used, bound 0.05."""
    e_used = 0.97 * math.exp(-35.0 / 300.0)
    near = restitution_check(e_used, 330.0, 0.97)
    assert near["restitution_at_impact_median"] == pytest.approx(0.97 * math.exp(-35.0 / 330.0), rel=1e-12)
    assert near["restitution_mismatch"] is False
    far = restitution_check(e_used, 100.0, 0.97)  # e(100) = 0.684, 0.18 below
    assert far["restitution_mismatch"] is True
    assert restitution_check(e_used, None, 0.97) == {"restitution_at_impact_median": None,
                                                      "restitution_mismatch": False}


def test_restitution_advice_only_where_the_collisions_are_impacts(caplog):
    """The run warns and advises setting particles.restitution when the measured median St
    implies another e over a fixed bed (S1), not over an erodible bed (E3), whose counted
    collisions are mostly contacts inside the deposit; the summary keys are the same.
    St = 1 implies e = 0.97 exp(-35) (about 0), far from either case's estimate."""
    from coupling.driver.run import _contact_summary

    for name, warned in (("S1", True), ("E3", False)):
        case = load_case(ROOT / "cases" / f"{name}.toml")
        caplog.clear()
        with caplog.at_level(logging.INFO, logger="coupling.driver.run"):
            out = _contact_summary(case, 1.0)
        assert out["restitution_mismatch"] is True, name
        assert out["restitution_at_impact_median"] == pytest.approx(0.97 * math.exp(-35.0), rel=1e-12)
        warnings = [r for r in caplog.records if r.levelno >= logging.WARNING]
        assert bool(warnings) is warned, name
        if warned:
            assert "particles.restitution" in warnings[0].getMessage()
        else:
            assert any("deposit" in r.getMessage() for r in caplog.records), name


def test_defaults_are_the_literature_physics():
    p = ParticleConfig()
    assert (p.drag_law, p.streamwise_gravity, p.shear_lift, p.restitution, p.friction) == \
        ("standard", True, False, 0.0, 0.10)
    assert load_case(ROOT / "cases" / "S1.toml").physics.preset == "default"


def test_reference_preset_sets_the_reference_equations():
    case = load_case(ROOT / "cases" / "S1.toml").replace(physics={"preset": "reference"})
    p = case.particles
    assert (p.drag_law, p.streamwise_gravity, p.shear_lift, p.restitution, p.friction) == \
        ("reference", False, False, 0.8, 0.4)
    assert (case.bed.layout, case.bed.sheltering) == ("settled", False)  # the bed of the reference model
    assert case.contact_restitution == 0.8
    assert case_from_dict(case.to_dict()) == case  # the stored case reads back as it was


def test_reference_preset_refuses_a_contradicting_setting(tmp_path):
    text = (ROOT / "cases" / "S1.toml").read_text()
    path = tmp_path / "S1ref.toml"
    path.write_text(text.replace('model = "saltation"', 'model = "saltation"\ndrag_law = "standard"')
                    + '\n[physics]\npreset = "reference"\n')
    with pytest.raises(ConfigError, match=r"particles.drag_law = 'standard'.*physics.preset = 'reference'"):
        load_case(path)
    # the same value as the preset's is accepted
    path.write_text(text.replace('model = "saltation"', 'model = "saltation"\ndrag_law = "reference"')
                    + '\n[physics]\npreset = "reference"\n')
    assert load_case(path).particles.drag_law == "reference"
    with pytest.raises(ConfigError, match="physics.preset = 'paper'"):
        case_from_dict({"physics": {"preset": "paper"}})


def test_reference_preset_runs_bit_for_bit_as_its_settings_written_out(tmp_path):
    """Real LIGGGHTS, S1 shortened to 0.05 s of spin-up and 0.05 s measured: every number of
    the summary (but wall time and the preset's name) and the final grain positions agree
    exactly. Dropping one preset setting from the written-out case (e.g. friction 0.4) fails."""
    import h5py
    import numpy as np

    from coupling.driver.run import Run

    short = {"supply": {"min_spinup": 0.0, "max_spinup": 0.05, "initial_grains": 60, "control": False},
             "run": {"sim_time": 0.05, "seed": 3}, "output": {"snapshot_every": 0.05}}
    base = load_case(ROOT / "cases" / "S1.toml")
    with_preset = base.replace(physics={"preset": "reference"}, **short)
    written_out = base.replace(particles={"drag_law": "reference", "streamwise_gravity": False, "shear_lift": False,
                                          "restitution": 0.8, "friction": 0.4, "youngs_modulus": 5.0e6},
                               bed={"layout": "settled", "sheltering": False}, dem={"timestep": 2.0e-5}, **short)
    assert written_out.physics.preset == "default"
    summaries, positions = [], []
    for label, case in (("preset", with_preset), ("explicit", written_out)):
        summaries.append(Run(case, tmp_path / label, progress=False).execute())
        with h5py.File(tmp_path / label / "run.h5", "r") as h5:
            groups = sorted(h5["snapshots/particles"].keys())
            last = h5["snapshots/particles"][groups[-1]]
            positions.append(np.concatenate([np.array(last[k]) for k in ("x", "y", "z", "u", "v", "w")]))
    a, b = summaries
    assert a["preset"] == "reference" and b["preset"] == "default"
    skip = {"wall_time", "preset"}
    differing = [k for k in a if k not in skip and json.dumps(a[k], sort_keys=True) != json.dumps(b[k], sort_keys=True)]
    assert not differing, {k: (a[k], b[k]) for k in differing}
    assert a["n_mobile"] == 60 and a["q_s"] > 0
    assert np.array_equal(positions[0], positions[1])


@pytest.mark.slow
def test_reference_preset_reproduces_the_reference_model_of_the_code_before(tmp_path):
    """S1 shortened as ``tests/test_regression.py`` shortens it (1 s spin-up, 2 s measured,
    seed 1) with ``preset = "reference"``, against the same model as the code of commit
    b83d5c9 ran it before the preset existed (``streamwise_gravity = false``; 8 seeds in
    ``tests/reference/S1_reference_preset.json``): each of the 7 numbers within the
    prediction interval of one new run about the mean of the 8, at the level that gives the 7
    comparisons 95 % together (Sidak; 3.96 x their spread, the rule of
    ``tests/test_regression.py``). About 20-80 s. On the same code seed 1 gives the same numbers
    as then to the last digit (U_mean 1.026090804, q_s 5.596859805e-4; run again 2026-12-21).
    With 4 seeds and against the seed-1 run alone (the rule until 2026-12-21) the bound was
    0.0038 in U_mean where the 8 seeds spread by 0.0035: a mere reordering of floating-point
    work (the compiled fluid step) put U_mean 0.0062 from seed 1's and failed. Without the
    preset (the default physics; 2026-12-21) the same run gives U_mean 1.0876, 4.3 bounds from
    the mean, and 6 of the 7 numbers outside: it fails."""
    from coupling.driver.run import Run
    from tests.test_regression import QUANTITIES, shortened_case

    reference = json.loads((ROOT / "tests" / "reference" / "S1_reference_preset.json").read_text())
    assert reference["test_seed"] == 1
    case = shortened_case("S1", 1).replace(physics={"preset": "reference"})
    summary = Run(case, tmp_path / "S1", progress=False).execute()
    assert summary["stop_reason"] == "stop_time" and summary["preset"] == "reference"
    assert reference["seeds"] == list(range(1, 9)) and len(reference["quantities"]) == len(QUANTITIES)
    level = 0.95 ** (1.0 / len(QUANTITIES))
    factor = stats.t.ppf(0.5 + 0.5 * level, len(reference["seeds"]) - 1) * math.sqrt(1.0 + 1.0 / len(reference["seeds"]))
    outside = {}
    for key in QUANTITIES:
        q = reference["quantities"][key]
        assert q["mean"] == pytest.approx(np.mean(q["per_seed"]), rel=1e-12), key
        assert q["bound"] == pytest.approx(factor * np.std(q["per_seed"], ddof=1), rel=1e-12), key
        if abs(float(summary[key]) - q["mean"]) > q["bound"]:
            outside[key] = (summary[key], q["mean"], q["bound"])
    assert not outside, outside
