"""The layouts of the fixed layer (``bed.layout``, issue 12 point 5): the random dense layer,
the two close-packed lattices, the settled bed of before, and refused settings.

Expected values are written out here from the geometry: the grain count of the random
dense layer from its target coverage, the lattices' counts and coverage from the periods that
fit the slab, worked out by hand below; the settled bed's count, coverage and crest from the
code before the option existed.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from coupling.config.case import Case
from coupling.config.monolayer import (fit_hexagonal_lattice, hexagonal_discs, hexatic_order, nearest_distances,
                                       random_dense_discs)
from coupling.config.settings import BedConfig, BedLayout, ConfigError, DemConfig, DomainConfig, ParticleConfig
from coupling.engine.bed import BED_TYPE, FluidFacts, GranularBed

ROOT = Path(__file__).resolve().parents[1]
D = 0.005  # grain diameter of the flume cases [m]
#: the S1/H3 slab [m]
S1_SLAB = (0.2, 0.06)
#: slabs that hold whole periods of the undeformed lattice: 8 d along the rows, 8 rows of
#: pitch sqrt(3)/2 d across them
ALONG_EXACT = (8 * D, 8 * 0.5 * math.sqrt(3.0) * D)
ACROSS_EXACT = (8 * 0.5 * math.sqrt(3.0) * D, 8 * D)


def build(lmp, layout, length_x, width, seed=1, dem=None, **particle_kw):
    bed = GranularBed(lmp, ParticleConfig(**particle_kw), BedConfig(layout=layout),
                      DomainConfig(length_x=length_x, width=width),
                      dem or DemConfig(), FluidFacts(slope=0.03, depth=0.0385), seed=seed)
    bed.build()
    return bed


def bed_grains(lmp):
    types = lmp.atom_array("type")
    return lmp.atom_array("x")[types == BED_TYPE].copy()


# -- random dense ---------------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_random_dense_layer_is_dense_random_and_free_of_overlaps(seed):
    """On the S1 slab: N = round(0.83 L W / (pi d^2 / 4)) = round(0.83 * 0.012 / 1.9635e-5)
    = 507 grains (coverage 0.8296), inside the band 0.82-0.85 of random close packing of
    equal discs (Berryman 1983: 0.82 +- 0.02; up to 0.85-0.86 in later work); no two centres
    closer than d (1 - 1e-6); the global hexatic order |Psi_6| below 0.5, half the lattice's
    1 (measured: 0.05, 0.25, 0.36 for seeds 1-3)."""
    L, W = S1_SLAB
    discs = random_dense_discs(L, W, D, seed)
    expected = round(0.83 * L * W / (math.pi * D * D / 4.0))
    assert len(discs) == expected == 507
    coverage = len(discs) * math.pi * D * D / 4.0 / (L * W)
    assert 0.82 <= coverage <= 0.85, coverage
    box = np.array([L, W])
    assert nearest_distances(discs, box).min() >= D * (1.0 - 1e-6)
    global_order, _ = hexatic_order(discs, box)
    assert global_order < 0.5, global_order
    if seed == 1:  # and it comes from the seed: the same seed gives the same layer
        assert np.array_equal(discs, random_dense_discs(L, W, D, seed))


def test_hexatic_order_of_the_lattice_is_one():
    """The randomness measure itself: 1 on the undeformed lattice (to round-off)."""
    L, W = ALONG_EXACT
    order, local = hexatic_order(hexagonal_discs(BedLayout.HEXAGONAL_ALONG, L, W, D), np.array([L, W]))
    assert order == pytest.approx(1.0, abs=1e-9) and local == pytest.approx(1.0, abs=1e-9)


def test_random_dense_bed_lies_on_the_floor_in_the_engine(lmp):
    """Through LIGGGHTS on a 10 d x 6 d slab: the grains created are the computed ones, every
    centre half a diameter above the floor (to 1e-12 m), none closer than d (1 - 1e-6) to
    another; the crest is the floor plus d and the coverage reported the count's. And no
    hole reaches the floor (a grain falling into one would stay sheltered for good, as in the
    settled bed before its holes were filled): measured largest floor clearance 0.78 d
    (seed 2; 0.82-0.98 d on the S1 slab for seeds 1-3)."""
    L, W = 0.05, 0.03
    bed = build(lmp, "random_dense", L, W, seed=2)
    x = bed_grains(lmp)
    discs = random_dense_discs(L, W, D, 2)
    assert len(x) == len(discs) == bed.facts.n_bed == round(0.83 * L * W / (math.pi * D * D / 4.0))
    assert np.max(np.abs(x[:, 1] - (bed.y_wall + 0.5 * D))) <= 1e-12
    assert nearest_distances(x[:, [0, 2]], np.array([L, W])).min() >= D * (1.0 - 1e-6)
    assert bed.facts.crest_level == pytest.approx(bed.y_wall + D, abs=1e-12)
    assert bed.facts.coverage == pytest.approx(len(x) * math.pi * D * D / 4.0 / (L * W), rel=1e-12)
    # no hole down to the floor: on a grid of 0.03 d (offset from the grains), no floor centre
    # clears every grain by d; without one grain, its place does
    from tests.test_dem import _floor_clearance

    assert _floor_clearance(bed, x, 0.03 * D) < D
    assert _floor_clearance(bed, x[1:], 0.03 * D) >= D * (1.0 - 0.03)


# -- the lattices ---------------------------------------------------------------------------

def bond_angles(points, box, diameter):
    """Angles [rad] in the bed plane, measured from x towards z and folded into [0, pi), of
    every bond between centres closer than diameter (1 + 1e-9)."""
    from scipy.spatial import cKDTree

    q = np.mod(points, box)
    pairs = cKDTree(q, boxsize=box).query_pairs(diameter * (1.0 + 1e-9), output_type="ndarray")
    sep = q[pairs[:, 1]] - q[pairs[:, 0]]
    sep -= box * np.round(sep / box)
    return np.mod(np.arctan2(sep[:, 1], sep[:, 0]), np.pi)


@pytest.mark.parametrize("layout, slab, row_angle", [
    ("hexagonal_along", ALONG_EXACT, 0.0),
    ("hexagonal_across", ACROSS_EXACT, 0.5 * math.pi),
])
def test_lattice_rows_point_along_or_across_the_flow(lmp, layout, slab, row_angle):
    """On a slab of whole periods, through LIGGGHTS: 64 grains (8 rows of 8), coverage
    64 (pi d^2/4) / (L W) = pi / (2 sqrt 3); every grain touching 6 neighbours at d, their
    bonds at the row angle (0 along x, 90 deg across) and +-60 deg from it, to 1e-9 rad."""
    L, W = slab
    bed = build(lmp, layout, L, W)
    x = bed_grains(lmp)
    assert len(x) == 64
    assert bed.facts.coverage == pytest.approx(math.pi / (2.0 * math.sqrt(3.0)), rel=1e-12)
    assert np.max(np.abs(x[:, 1] - (bed.y_wall + 0.5 * D))) <= 1e-12
    angles = bond_angles(x[:, [0, 2]], np.array([L, W]), D)
    assert len(angles) == 64 * 6 // 2
    expected = np.mod(row_angle + np.array([0.0, math.pi / 3.0, 2.0 * math.pi / 3.0]), math.pi)
    off = np.min(np.abs(np.angle(np.exp(2j * (angles[:, None] - expected[None, :])))) / 2.0, axis=1)
    assert np.max(off) <= 1e-9
    # the rows' own direction carries a third of the bonds
    along_rows = np.abs(np.angle(np.exp(2j * (angles - row_angle)))) / 2.0 <= 1e-9
    assert np.sum(along_rows) == 64


def test_lattices_fitted_to_the_S1_slab():
    """The S1 slab, 0.2 m x 0.06 m = 40 d x 12 d, by hand.

    Rows across the flow (rows along z): 12 grains of spacing d per row; rows along x at the
    pitch sqrt(3)/2 d = 0.00433 m, 0.2 / 0.00433 = 46.19, so 46 rows (even) of pitch
    0.2 / 46 = 0.8696 d (change 0.41 %); 552 grains, coverage 552 (pi/4) d^2 / 0.012.

    Rows along the flow: 12 d / (sqrt(3)/2 d) = 13.86 rows. 12 rows leave pitch 1.155 d
    (change 15.5 %); 14 rows give pitch 0.8571 d, then the diagonal bond
    sqrt(a^2/4 + 0.8571^2 d^2) >= d needs a >= 1.0302 d: 40 / 1.0302 = 38.8, so 38 grains
    per row, a = 40/38 d = 1.0526 d (change 5.26 %), diagonal 1.0059 d; 532 grains, coverage
    532 (pi/4) d^2 / 0.012 = 0.8705, 4.0 % below pi/(2 sqrt 3): accepted.
    """
    L, W = S1_SLAB
    across = fit_hexagonal_lattice(BedLayout.HEXAGONAL_ACROSS, L, W, D)
    assert (across.per_row, across.rows) == (12, 46)
    assert across.coverage == pytest.approx(552 * math.pi / 4.0 * D * D / (L * W), rel=1e-12)
    assert across.change == pytest.approx(0.2 / 46 / (0.5 * math.sqrt(3.0) * D) - 1.0, rel=1e-9)
    along = fit_hexagonal_lattice(BedLayout.HEXAGONAL_ALONG, L, W, D)
    assert (along.per_row, along.rows) == (38, 14)
    assert along.coverage == pytest.approx(532 * math.pi / 4.0 * D * D / (L * W), rel=1e-12)
    assert along.change == pytest.approx(40.0 / 38.0 - 1.0, rel=1e-9)
    for layout in (BedLayout.HEXAGONAL_ALONG, BedLayout.HEXAGONAL_ACROSS):
        discs = hexagonal_discs(layout, L, W, D)
        assert nearest_distances(discs, np.array([L, W])).min() >= D * (1.0 - 1e-12)
    assert len(hexagonal_discs(BedLayout.HEXAGONAL_ALONG, L, W, D)) == 532


@pytest.mark.parametrize("layout, row_angle", [("hexagonal_along", 0.0), ("hexagonal_across", 0.5 * math.pi)])
def test_lattice_orientation_on_a_square_slab(layout, row_angle):
    """On a 14 d x 14 d slab both lattices fit the same way (14 grains a row, 14 d / (sqrt(3)/2
    d) = 16.17, so 16 rows at pitch 0.875 d, +1.0 %), so only the orientation tells them
    apart: the bonds at exactly d are the rows' own (the diagonal ones are
    sqrt(0.25 + 0.875^2) d = 1.0078 d), 14 x 16 = 224 of them, at 0 (along x) or 90 deg
    (along z) to 1e-9 rad; coverage 224 (pi/4) d^2 / (14 d)^2 = 0.8976."""
    L = W = 14 * D
    discs = hexagonal_discs(BedLayout(layout), L, W, D)
    assert len(discs) == 224
    assert fit_hexagonal_lattice(BedLayout(layout), L, W, D).coverage == pytest.approx(
        224 * math.pi / 4.0 / 196.0, rel=1e-12)
    angles = bond_angles(discs, np.array([L, W]), D)
    assert len(angles) == 224
    assert np.max(np.abs(np.angle(np.exp(2j * (angles - row_angle)))) / 2.0) <= 1e-9


# -- settled: the bed of before -------------------------------------------------------------

def test_settled_bed_is_unchanged(lmp):
    """``settled`` is the bed every run built before ``bed.layout`` existed. Measured on
    commit fc5d706 (the code before this option) with GranularBed(..., BedConfig(),
    DomainConfig(length_x=0.05, width=0.03), ..., seed=1).build(): 62 frozen grains
    (coverage 0.8115781021773633), crest 0.001626049103028512 m, 1 hole filled. Bit for bit:
    the count and the hole count exactly, the crest to 1e-15 m. The poured grains settle with
    the contact settings of the case, so the bed is built with those of fc5d706 (e = 0.8,
    mu = 0.4, E = 5 MPa with a DEM step of 2e-5 s; the immersed defaults of issue 12 point 2
    settle it to 48 grains)."""
    bed = build(lmp, "settled", 0.05, 0.03, seed=1, dem=DemConfig(timestep=2.0e-5), restitution=0.8,
                friction=0.4, youngs_modulus=5.0e6)
    assert bed.facts.n_bed == 62 and bed.holes_filled == 1
    assert bed.facts.coverage == pytest.approx(0.8115781021773633, rel=1e-14)
    assert abs(bed.facts.crest_level - 0.001626049103028512) <= 1e-15


def test_default_layout_is_random_dense():
    assert BedConfig().layout is BedLayout.RANDOM_DENSE and Case().bed.layout is BedLayout.RANDOM_DENSE


# -- refused settings -----------------------------------------------------------------------

def test_unknown_layout_is_refused():
    with pytest.raises(ConfigError, match="bed.layout = 'hexagonal' is not allowed: must be one of "
                                          "settled, random_dense, hexagonal_along, hexagonal_across"):
        BedConfig(layout="hexagonal")


def test_lattice_on_a_slab_without_a_fit_is_refused():
    """10 d x 6 d: rows along x fit 6 rows (pitch 1.155 d), coverage at most 0.785, 13 % below
    0.9069; rows across fit 10 rows of 6 the same way. Both refused, naming the setting."""
    for layout in ("hexagonal_along", "hexagonal_across"):
        with pytest.raises(ConfigError, match=f"bed.layout = '{layout}' is not allowed on a 0.05 m x 0.03 m slab"):
            Case().replace(bed={"layout": layout}, domain={"length_x": 0.05, "width": 0.03})
    assert Case().replace(bed={"layout": "hexagonal_across"}).bed.layout is BedLayout.HEXAGONAL_ACROSS  # S1 slab


def test_lattice_keeps_an_even_number_of_rows():
    """8 d x 7 row pitches: 7 rows would fit exactly but cannot be periodic (the first and the
    last row are both unshifted, 0.866 d apart across the boundary); 8 rows (pitch 0.758 d)
    overlap on the diagonals, 6 rows (pitch 1.010 d) cover 48 (pi/4) d^2 / (8 d x 6.06 d)
    = 0.777, 14 % below 0.9069: refused."""
    with pytest.raises(ConfigError, match="bed.layout = 'hexagonal_along' is not allowed"):
        fit_hexagonal_lattice(BedLayout.HEXAGONAL_ALONG, 8 * D, 7 * 0.5 * math.sqrt(3.0) * D, D)


def bedload(*args):
    return subprocess.run([sys.executable, "-m", "coupling", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=600)


def test_bad_layout_in_a_case_file_is_exit_2_with_one_line(tmp_path):
    case = tmp_path / "bad.toml"
    case.write_text('name = "bad"\n[domain]\nlength_x = 0.05\nwidth = 0.03\n[bed]\nlayout = "hexagonal_along"\n')
    proc = bedload("run", str(case), "--sim-time", "0.1", "--out", str(tmp_path / "run"), "--no-progress")
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "bed.layout = 'hexagonal_along' is not allowed" in lines[0], proc.stderr


def test_summary_carries_the_bed_layout_and_coverage(tmp_path):
    """A short one-way run on a slab of whole lattice periods: the summary's ``bed_layout``
    and ``bed_coverage`` (pi / (2 sqrt 3) written out)."""
    L, W = ACROSS_EXACT
    case = tmp_path / "lattice.toml"
    case.write_text(f'name = "lattice"\n[flow]\nslope = 0.03\ndepth = 0.0385\n[domain]\nlength_x = {L!r}\n'
                    f'width = {W!r}\n[bed]\nlayout = "hexagonal_across"\n[coupling]\nflow = "log_law"\n'
                    '[supply]\nq_s = 5.21e-4\ninitial_grains = 5\ncontrol = false\nmin_spinup = 0.0\n'
                    'max_spinup = 0.02\n')
    proc = bedload("run", str(case), "--sim-time", "0.02", "--out", str(tmp_path / "run"), "--json",
                   "--no-progress")
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["bed_layout"] == "hexagonal_across"
    assert summary["bed_coverage"] == pytest.approx(math.pi / (2.0 * math.sqrt(3.0)), rel=1e-12)


def test_random_dense_beyond_its_quench_is_refused():
    """A slab whose random dense layer needs more than MAX_RANDOM_DENSE_GRAINS grains is refused
    before anything builds: 7 m x 0.03 m of 5 mm grains needs round(0.83 x 0.21 / 1.9635e-5)
    = 8877 grains (a fuzzed case that built for over 300 s before this check); 0.6 m x 0.06 m
    needs 1522, 0.59 m x 0.06 m 1496."""
    for length, n in ((7.0, 8877), (0.6, 1522)):
        width = 0.03 if length == 7.0 else 0.06
        with pytest.raises(ConfigError, match=f"bed.layout = 'random_dense' is not allowed: on a {length} m x "
                                              f"{width} m slab .* needs {n} "):
            Case().replace(domain={"length_x": length, "width": width})
    assert Case().replace(domain={"length_x": 0.59, "width": 0.06}).bed.layout is BedLayout.RANDOM_DENSE
    assert Case().replace(domain={"length_x": 7.0, "width": 0.03}, bed={"layout": "settled"}).bed.layout \
        is BedLayout.SETTLED
