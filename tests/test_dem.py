"""The DEM setup on the real LIGGGHTS: gravity, drag hook, restitution, the two models, the bed.

Every test here runs LIGGGHTS 3.8 through the ctypes wrapper; nothing is mocked.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from coupling.config.settings import ConfigError, ParticleConfig
from coupling.engine.bed import BED_TYPE, MOBILE_TYPE, FluidFacts, gravity_vector
from tests.conftest import small_bed


def rows_by_id(lmp, wanted):
    ids = lmp.atom_array("id")
    return np.array([int(np.flatnonzero(ids == w)[0]) for w in wanted])


def place(lmp, atom_id, position, velocity=(0.0, 0.0, 0.0)):
    row = rows_by_id(lmp, [atom_id])[0]
    lmp.atom_array("x")[row] = position
    lmp.atom_array("v")[row] = velocity
    lmp.atom_array("omega")[row] = 0.0


def new_grain(bed, position, velocity=(0.0, 0.0, 0.0)):
    """Create one mobile grain at ``position`` and return its id."""
    before = bed.max_id()
    assert bed.add_grains(1) == 1
    atom_id = before + 1
    place(bed.lmp, atom_id, position, velocity)
    return atom_id


def test_free_fall_matches_analytic_trajectory(lmp):
    """Velocity Verlet integrates a constant acceleration exactly: tolerance 1e-9 relative
    leaves room for round-off only."""
    bed = small_bed(lmp, slope=0.05)
    g_mag, ex, ey = gravity_vector(bed.particles, bed.fluid)
    x0 = np.array([0.02, bed.y_origin + 0.03, 0.015])
    v0 = np.array([0.1, 0.05, 0.0])
    gid = new_grain(bed, x0, v0)
    steps = 2000
    bed.run(steps, setup=True)
    t = steps * bed.dem.timestep
    row = rows_by_id(lmp, [gid])[0]
    x = lmp.atom_array("x")[row]
    accel = g_mag * np.array([ex, ey, 0.0])
    expected_disp = v0 * t + 0.5 * accel * t * t
    disp = x - x0
    disp[0] -= bed.domain.length_x * np.round((disp[0] - expected_disp[0]) / bed.domain.length_x)
    assert np.max(np.abs(disp - expected_disp)) <= 1e-9 * np.max(np.abs(expected_disp))
    # DESIGN 4.1 with added mass: the full weight along the slope, g sigma sin / (sigma + C_M rho),
    # the submerged weight across it, g (sigma - rho) cos / (sigma + C_M rho)
    cos = math.sqrt(1 - 0.05 ** 2)
    assert g_mag * ex == pytest.approx(9.81 * 2600.0 * 0.05 / 3100.0, rel=1e-14)
    assert g_mag * ey == pytest.approx(-9.81 * 1600.0 * cos / 3100.0, rel=1e-14)


def test_reference_form_drops_streamwise_gravity():
    p = ParticleConfig(streamwise_gravity=False)
    g_mag, ex, ey = gravity_vector(p, FluidFacts(slope=0.05, depth=0.04))
    assert ex == 0.0 and ey == -1.0
    assert g_mag == pytest.approx(9.81 * 1600 / 3100 * math.sqrt(1 - 0.0025), rel=1e-14)


def test_drag_hook_gives_analytic_acceleration(lmp):
    """A constant force through the drag hook: dv = (F/m + g) N dt after a setup run;
    without setup the previous drag acts for the first half step (velocity Verlet)."""
    bed = small_bed(lmp, slope=0.03)
    g_mag, ex, ey = gravity_vector(bed.particles, bed.fluid)
    gid = new_grain(bed, [0.02, bed.y_origin + 0.03, 0.015])
    row = rows_by_id(lmp, [gid])[0]
    mass = lmp.atom_array("rmass")[row]
    force = np.array([2.0e-4, 1.0e-4, -0.5e-4])
    lmp.fix_array("drag")[row] = force
    v_before = lmp.atom_array("v")[row].copy()
    steps = 100
    bed.run(steps, setup=True)
    dt = bed.dem.timestep
    row = rows_by_id(lmp, [gid])[0]
    dv = lmp.atom_array("v")[row] - v_before
    gravity = g_mag * np.array([ex, ey, 0.0])
    assert dv == pytest.approx((force / mass + gravity) * steps * dt, rel=1e-10, abs=1e-15)
    # second interval without setup: the old force acts for half a step
    new_force = np.array([-1.0e-4, 3.0e-4, 0.0])
    lmp.fix_array("drag")[row] = new_force
    v_before = lmp.atom_array("v")[row].copy()
    bed.run(steps)
    row = rows_by_id(lmp, [gid])[0]
    dv = lmp.atom_array("v")[row] - v_before
    expected = ((steps - 0.5) * new_force + 0.5 * force) / mass * dt + gravity * steps * dt
    assert dv == pytest.approx(expected, rel=1e-10, abs=1e-15)


def _highest_bed_grain(lmp):
    types = lmp.atom_array("type")
    x = lmp.atom_array("x")
    bed_rows = np.flatnonzero(types == BED_TYPE)
    top = bed_rows[np.argmax(x[bed_rows, 1])]
    return x[top].copy()


def test_head_on_rebound_on_bed_has_configured_restitution(lmp):
    """Normal velocity ratio within 3 % of e (the Hertz damping of LIGGGHTS is set from e)."""
    e = 0.8
    bed = small_bed(lmp, restitution=e, slope=0.03, streamwise_gravity=False)
    target = _highest_bed_grain(lmp)
    d = bed.particles.diameter
    v_in = -0.3
    gid = new_grain(bed, target + [0.0, 1.3 * d, 0.0], (0.0, v_in, 0.0))
    bed.run(1, setup=True)
    vy, gap = [], []
    for _ in range(1500):
        bed.run(2)
        row = rows_by_id(lmp, [gid])[0]
        vy.append(lmp.atom_array("v")[row, 1])
        gap.append(np.linalg.norm(lmp.atom_array("x")[row] - target) - d)
    vy, gap = np.array(vy), np.array(gap)
    touching = np.flatnonzero(gap < 0)
    assert touching.size > 0, "the grain never reached the bed"
    before = vy[touching[0] - 1]
    after = vy[touching[-1] + 1]
    ratio = -after / before
    print(f"restitution measured {ratio:.4f} for e = {e}")
    assert ratio == pytest.approx(e, rel=0.03)


def _two_grains_on_collision_course(bed):
    d = bed.particles.diameter
    y = bed.y_origin + 0.02
    a = new_grain(bed, [0.02, y, 0.015], (0.2, 0.0, 0.0))
    b = new_grain(bed, [0.02 + 3 * d, y, 0.015], (-0.2, 0.0, 0.0))
    return a, b


@pytest.mark.parametrize("model", ["saltation", "collision"])
def test_mobile_grains_pass_through_or_collide_and_both_hit_the_bed(lmp, model):
    bed = small_bed(lmp, model=model, streamwise_gravity=False)
    a, b = _two_grains_on_collision_course(bed)
    dt = bed.dem.timestep
    bed.run(1, setup=True)
    bed.run(int(round(0.07 / dt)))  # 0.07 s: they meet after 0.025 s, 2.5 cm above the bed
    rows = rows_by_id(bed.lmp, [a, b])
    vx = bed.lmp.atom_array("v")[rows, 0]
    if model == "saltation":
        assert vx == pytest.approx([0.2, -0.2], abs=1e-12)
    else:
        assert vx[0] < -0.1 and vx[1] > 0.1, f"no collision: vx = {vx}"
    # then both fall on the bed and bounce: vertical velocity turns positive
    bounced = np.zeros(2, dtype=bool)
    for _ in range(150):  # up to 0.15 s
        bed.run(int(round(1.0e-3 / dt)))
        rows = rows_by_id(bed.lmp, [a, b])
        bounced |= bed.lmp.atom_array("v")[rows, 1] > 0.02
        if bounced.all():
            break
    assert bounced.all(), f"grains did not bounce off the bed in the {model} model"


def test_contact_count_is_zero_in_saltation_and_not_in_collision(tmp_path):
    from coupling.engine.liggghts import Liggghts

    counts = {}
    for model in ("saltation", "collision"):
        with Liggghts(tmp_path / f"log.{model}") as instance:
            bed = small_bed(instance, model=model, streamwise_gravity=False)
            d = bed.particles.diameter
            # two grains touching, at rest, high above the bed
            y = bed.y_origin + 0.02
            new_grain(bed, [0.02, y, 0.015])
            new_grain(bed, [0.02 + 0.98 * d, y, 0.015])
            bed.run(1, setup=True)
            counts[model] = bed.grain_contacts()
    assert counts == {"saltation": 0, "collision": 1}


def test_a_second_instance_in_one_process_prints_nothing_to_the_console(tmp_path, capfd):
    """LIGGGHTS warns of duplicate style-table entries (to stderr, about 240 lines) when a
    second instance opens in a process that had one: scripts on the API run many. The lines go
    to that instance's ``<log>.stdout`` file; stdout and stderr stay clean."""
    from coupling.engine.liggghts import Liggghts

    for k in range(2):
        with Liggghts(tmp_path / f"log.{k}") as instance:
            small_bed(instance)
    out, err = capfd.readouterr()
    assert "collision detected" not in out + err, (out + err)[:500]
    second = (tmp_path / "log.1.stdout").read_text()
    assert "Style collision detected" in second  # the engine did print them, there


def test_fixed_bed_never_moves_and_is_a_random_monolayer(lmp):
    """The settled layout (poured and settled; the random dense one: tests/test_bed_layout.py)."""
    bed = small_bed(lmp, model="collision", layout="settled")
    types = lmp.atom_array("type")
    ids = lmp.atom_array("id")
    bed_ids = np.sort(ids[types == BED_TYPE])
    before = lmp.atom_array("x")[rows_by_id(lmp, bed_ids)].copy()
    bed.add_grains(40)
    bed.run(1, setup=True)
    for _ in range(20):
        bed.run(100)
    after = lmp.atom_array("x")[rows_by_id(lmp, bed_ids)]
    assert np.array_equal(before, after)
    assert np.sum(lmp.atom_array("type") == MOBILE_TYPE) == 40
    facts = bed.facts
    d = bed.particles.diameter
    # random monolayer of equal spheres: disc coverage between random sequential
    # adsorption (0.547) and random close packing of discs (about 0.84)
    assert 0.547 <= facts.coverage <= 0.84, facts
    # crest: grains resting on the floor have their top at y_wall + d; some sit a little higher
    assert bed.y_wall + d <= facts.crest_level <= bed.y_wall + 1.3 * d
    assert facts.y_origin == pytest.approx(facts.crest_level - 0.25 * d)


def test_unknown_model_is_a_clear_error():
    with pytest.raises(ConfigError, match="particles.model = 'sheetflow'.*saltation, collision"):
        ParticleConfig(model="sheetflow")


def test_template_field_left_unfilled_is_a_clear_error():
    from coupling.engine.templates import TemplateError, render

    with pytest.raises(TemplateError, match="gravity_y"):
        render("gravity", gravity_magnitude=5.0, gravity_x=0.0)
    with pytest.raises(TemplateError, match="unknown DEM template"):
        render("model_sheetflow")


def test_missing_library_says_how_to_install(monkeypatch, tmp_path):
    from coupling.engine import liggghts

    monkeypatch.setenv("LIGGGHTS_LIBRARY", str(tmp_path / "libliggghts.so"))
    with pytest.raises(liggghts.LiggghtsNotFound, match="apt-get install liggghts"):
        liggghts.Liggghts(tmp_path / "log")


def _floor_clearance(bed, positions, spacing):
    """Largest distance from a floor centre (0.5 d up) on a fine grid to the nearest grain
    centre in ``positions`` (periodic in x and z): over d, a grain fits on the floor there."""
    from scipy.spatial import cKDTree

    d = bed.particles.diameter
    L, W = bed.domain.length_x, bed.domain.width
    y_floor = bed.y_wall + 0.5 * d
    offset = 0.37 * spacing  # a grid other than the builder's
    gx, gz = np.meshgrid(np.arange(offset, L, spacing), np.arange(offset, W, spacing), indexing="ij")
    box = np.array([L, 1e3, W])

    def wrap(p):
        q = np.array(p, dtype=float)
        q[:, 0] %= L
        q[:, 2] %= W
        q[:, 1] -= y_floor - 10.0
        return np.clip(q, 0.0, np.nextafter(box, 0.0))

    cand = np.column_stack([gx.ravel(), np.full(gx.size, y_floor), gz.ravel()])
    return float(cKDTree(wrap(positions), boxsize=box).query(wrap(cand), k=1)[0].max())


def test_fixed_bed_has_no_hole_down_to_the_floor(lmp):
    """A grain that reaches the floor through a hole of the layer is sheltered for good (in
    the saltation model the transport then drifts down through a run). On a grid finer than
    and offset from the builder's, no floor centre clears the bed by more than
    HOLE_CLEARANCE + HOLE_GRID/sqrt(2) (what the builder's grid can miss); without the
    grains it put into holes, the same check finds room for a grain (> 1.02 d)."""
    from coupling.engine.bed import HOLE_CLEARANCE, HOLE_GRID

    bed = small_bed(lmp, model="saltation", layout="settled")
    d = bed.particles.diameter
    x = lmp.atom_array("x").copy()
    ids = lmp.atom_array("id").copy()
    assert bed.holes_filled > 0  # this bed had holes
    assert _floor_clearance(bed, x, 0.03 * d) < (HOLE_CLEARANCE + HOLE_GRID / math.sqrt(2.0)) * d
    # the filled holes are the atoms created last
    without = x[ids <= ids.max() - bed.holes_filled]
    assert _floor_clearance(bed, without, 0.03 * d) > HOLE_CLEARANCE * d


def test_lid_is_elastic_and_frictionless_and_counts_the_contact(lmp):
    """One grain thrown at the lid with a tangential velocity (DESIGN 4.3).

    Frictionless: the lid exerts no tangential force, and nothing else acts along x and z
    (no drag, gravity normal to the bed), so the tangential velocity and the spin must come
    out unchanged to round-off (bound 1e-12 relative). Elastic: the normal speed after the
    impact, brought back to the height of the last sample before it (1/2 v_y^2 + g_y y is
    conserved off the lid), equals the impact speed up to the integration error of velocity
    Verlet over a Hertz contact resolved by about 35 steps (at the default 1 GPa),
    O((dt/t_c)^2) ~ 1e-3 at most (bound 1e-3 absolute on the ratio); a restitution of 0.99
    fails it.
    """
    bed = small_bed(lmp, slope=0.03, streamwise_gravity=False)
    g_mag, _, ey = gravity_vector(bed.particles, bed.fluid)
    g_y = -g_mag * ey  # > 0: the potential is g_y y
    d = bed.particles.diameter
    y_lid = bed.y_origin + bed.fluid.depth
    v_in = np.array([0.3, 0.25, -0.1])
    gid = new_grain(bed, [0.02, y_lid - 0.5 * d - 0.002, 0.015], v_in)
    bed.run(1, setup=True)
    assert bed.new_lid_contacts() == 0
    states, contacts = [], 0
    # 16 ms in samples of the lid's counting window (steps_per_interval DEM steps)
    for _ in range(int(round(16.0e-3 / (bed.steps_per_interval * bed.dem.timestep)))):
        bed.run(bed.steps_per_interval)
        contacts += bed.new_lid_contacts()
        row = rows_by_id(lmp, [gid])[0]
        states.append(np.concatenate([lmp.atom_array("x")[row], lmp.atom_array("v")[row],
                                      lmp.atom_array("omega")[row]]))
    states = np.array(states)
    gap = y_lid - states[:, 1] - 0.5 * d
    assert np.any(states[:, 4] < 0.0), "the grain never came back from the lid"
    # the last sample off the lid on the way up and the first one off it on the way down
    before = np.flatnonzero((states[:, 4] > 0.0) & (gap > 0.0))[-1]
    after = np.flatnonzero((states[:, 4] < 0.0) & (gap > 0.0))[0]
    # the normal speed after the impact brought back to the height of the sample before it
    # (energy of the normal motion: 1/2 v_y^2 + g_y y is conserved off the lid)
    v_n_after = math.sqrt(states[after, 4] ** 2 + 2.0 * g_y * (states[after, 1] - states[before, 1]))
    ratio = v_n_after / states[before, 4]
    print(f"normal speed after/before {ratio:.7f}, v_x {states[after, 3]:.12f}, "
          f"v_z {states[after, 5]:.12f}, lid contacts {contacts}")
    assert ratio == pytest.approx(1.0, abs=1e-3)
    assert states[after, 3] == pytest.approx(v_in[0], rel=1e-12)
    assert states[after, 5] == pytest.approx(v_in[2], rel=1e-12)
    assert np.all(np.abs(states[after, 6:9]) <= 1e-12)
    assert contacts == 1


@pytest.mark.parametrize("layout", ["random_dense", "settled"])
def test_floor_is_moved_just_below_the_frozen_layer(lmp, tmp_path, layout):
    """Once the bed is built, the floor wall lies FLOOR_CLEARANCE d = 0.01 d below the lowest
    frozen grain (the last ``fix floor`` of the journal), so that no frozen grain touches it:
    before, every frozen grain rested on the floor (the settled ones overlapping it under their
    weight) and each DEM step computed those contacts for nothing (the freeze zeroes them).
    Without the move the gap is 0 (random dense) or negative (settled), and this fails."""
    bed = small_bed(lmp, model="saltation", layout=layout)
    d = bed.particles.diameter
    frozen = lmp.atom_array("type") == BED_TYPE
    lowest = float(np.min(lmp.atom_array("x")[frozen, 1] - lmp.atom_array("radius")[frozen]))
    floors = [line.split() for line in (tmp_path / "journal.in").read_text().splitlines()
              if line.startswith("fix") and line.split()[1] == "floor"]
    assert len(floors) == 2  # the one the bed was built on, and the moved one
    y_floor = float(floors[-1][floors[-1].index("yplane") + 1])
    assert lowest - y_floor == pytest.approx(0.01 * d, rel=1e-9)


@pytest.mark.parametrize("youngs_modulus", [1.0e6, 7.0e10])
def test_engine_accepts_moduli_outside_its_si_defaults(lmp, youngs_modulus):
    """LIGGGHTS 3.8 refuses E < 5 MPa and E > 1 GPa in SI units unless told (``soft_particles``,
    ``hard_particles`` in dem_inputs/common.in); ``particles.youngs_modulus`` allows 1e4-1e12 Pa.
    Softer (SF1's 1.5 MPa) and glass-stiff grains (70 GPa, the stiffness check's 10 x steps)
    must both reach the engine: the bed is built and a grain falls onto it and rebounds."""
    from coupling.config.settings import BedConfig, DemConfig, DomainConfig
    from coupling.engine.bed import GranularBed

    bed = GranularBed(lmp, ParticleConfig(youngs_modulus=youngs_modulus, restitution=0.8, streamwise_gravity=False),
                      BedConfig(), DomainConfig(length_x=0.05, width=0.03), DemConfig(timestep=2.0e-7),
                      FluidFacts(slope=0.03, depth=0.0385), seed=1)
    bed.build()
    target = _highest_bed_grain(lmp)
    gid = new_grain(bed, target + [0.0, 1.05 * bed.particles.diameter, 0.0], (0.0, -0.3, 0.0))
    bed.run(1, setup=True)
    bed.run(10000)  # 2 ms: a Hertz contact lasts 0.9 ms at 1 MPa and 10 us at 70 GPa here
    v_y = lmp.atom_array("v")[rows_by_id(lmp, [gid])[0], 1]
    assert v_y > 0.0, f"the grain did not rebound (v_y = {v_y} m/s)"


def test_globals_follow_the_engine_and_clear_forgets_their_addresses(lmp):
    """``extract_global`` reads each global at the address LIGGGHTS gave once: the values
    follow runs and atom creation, and after ``clear`` (which deletes and recreates the
    objects they live in) they are those of the new, empty instance."""
    bed = small_bed(lmp)
    n = lmp.nlocal
    assert n == lmp.natoms == len(lmp.atom_array("id")) > 0
    step = lmp.timestep
    bed.run(3, setup=True)
    assert lmp.timestep == step + 3
    new_grain(bed, [0.02, bed.y_origin + 0.02, 0.015])
    assert lmp.nlocal == n + 1 == len(lmp.atom_array("id"))
    lmp.command("clear")
    assert lmp.nlocal == 0 and lmp.timestep == 0
