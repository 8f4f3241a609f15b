"""Tests of coupling.kernels.drag: drag laws and terminal velocity."""

import warnings

import numpy as np
import pytest

from coupling.kernels.drag import (
    A_2,
    A_3,
    DragLaw,
    di_felice_exponent,
    drag_force,
    reference_drag_coefficient,
    terminal_velocity,
)

RHO = 1000.0
NU = 1.0e-6
D = 5.0e-3
G = 9.81


def test_reference_law_matches_its_definition():
    rng = np.random.default_rng(3)
    u_rel = rng.normal(scale=0.3, size=(50, 2))
    d = rng.uniform(1e-3, 8e-3, 50)
    force = drag_force(u_rel, d, RHO, NU)
    speed = np.linalg.norm(u_rel, axis=1)
    c_d = reference_drag_coefficient(speed * d / NU)
    expected = (0.5 * RHO * c_d * A_2 * d**2 * speed)[:, None] * u_rel
    np.testing.assert_allclose(force, expected, rtol=1e-13)
    # Drag is parallel to the relative velocity and points along it.
    cross = force[:, 0] * u_rel[:, 1] - force[:, 1] * u_rel[:, 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-15 * np.abs(force).max() * speed.max())
    assert np.all(np.einsum("ij,ij->i", force, u_rel) > 0.0)


def test_drag_tends_to_stokes_at_low_reynolds_number():
    for re_p in (1e-2, 1e-4, 1e-8):
        u = re_p * NU / D
        force = drag_force(np.array([[u, 0.0]]), D, RHO, NU)
        stokes = 3.0 * np.pi * RHO * NU * D * u
        # F/F_Stokes = 1 + C_Dinf Re_p / 24 exactly for the reference law.
        assert force[0, 0] / stokes == pytest.approx(1.0 + 0.4 * re_p / 24.0, rel=1e-12)
        assert force[0, 1] == 0.0


def test_drag_is_finite_and_zero_at_zero_relative_velocity():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        force = drag_force(np.zeros((3, 2)), D, RHO, NU)
        force_df = drag_force(np.zeros((3, 2)), D, RHO, NU, "di_felice", voidage=0.5)
        c_d = reference_drag_coefficient(0.0)
        chi = di_felice_exponent(0.0)
    assert np.all(force == 0.0) and np.all(force_df == 0.0)
    assert c_d == np.inf
    assert chi == pytest.approx(3.7)


def test_di_felice_with_no_grains_around_equals_single_particle_law():
    rng = np.random.default_rng(4)
    u_rel = rng.normal(scale=0.5, size=(40, 2))
    single = drag_force(u_rel, D, RHO, NU, "reference")
    np.testing.assert_array_equal(drag_force(u_rel, D, RHO, NU, "di_felice", voidage=np.ones(40)), single)
    np.testing.assert_array_equal(drag_force(u_rel, D, RHO, NU, DragLaw("di_felice"), voidage=1.0), single)


# Di Felice (1994) as implemented today (coupling.kernels.drag, the *interstitial* form):
#     F = F_ref(u_r) alpha^(-chi),   chi = 3.7 - 0.65 exp(-(1.5 - log10 Re)^2 / 2),   Re = |u_r| d / nu,
#     F_ref = 1/2 rho (0.4 + 24/Re) (pi/4) d^2 |u_r| u_r,
# with u_r the interstitial relative velocity and Re built from it. Issue 11 replaces it by
# the superficial form (Re_s = alpha |u_r| d/nu, alpha^(2 - chi), Dallavalle C_D); this table
# is for today's law and must be recomputed then.
# Tabulated once with a pocket-calculator evaluation of the lines above (Python's math module,
# scalar floats), for d = 5 mm, rho = 1000 kg/m3, nu = 1e-6 m2/s, u_r = Re nu/d along x.
# Hand check of one row (Re = 100, alpha = 0.6): chi = 3.7 - 0.65 exp(-0.125) = 3.7 - 0.65 *
# 0.8824969 = 3.1263770; 0.6^(-3.1263770) = exp(3.1263770 * 0.5108256) = exp(1.5970362) = 4.938361;
# F_ref = 0.5 * 1000 * 0.64 * (pi/4) * 2.5e-5 * 0.02^2 = 2.513274e-6 N; F = 1.241145e-5 N.
DI_FELICE_TABLE = [
    # Re,        alpha, chi,            alpha^(-chi),     F [N]
    (1.0, 1.0, 3.488975896217, 1.000000000000e+00, 9.581857593449e-09),
    (1.0, 0.8, 3.488975896217, 2.178295024462e+00, 2.087211272091e-08),
    (1.0, 0.6, 3.488975896217, 5.943262877214e+00, 5.694749852990e-08),
    (1.0, 0.45, 3.488975896217, 1.621560588947e+01, 1.553756264244e-07),
    (10**1.5, 1.0, 3.050000000000, 1.000000000000e+00, 4.551172806534e-07),
    (10**1.5, 0.8, 3.050000000000, 1.975038380855e+00, 8.988740970806e-07),
    (10**1.5, 0.6, 3.050000000000, 4.749399326572e+00, 2.161533706246e-06),
    (10**1.5, 0.45, 3.050000000000, 1.142093955333e+01, 5.197866952017e-06),
    (100.0, 1.0, 3.126377013320, 1.000000000000e+00, 2.513274122872e-06),
    (100.0, 0.8, 3.126377013320, 2.008987511425e+00, 5.049136325637e-06),
    (100.0, 0.6, 3.126377013320, 4.938360966346e+00, 1.241145482612e-05),
    (100.0, 0.45, 3.126377013320, 1.213915412378e+01, 3.050902193284e-05),
    (1000.0, 1.0, 3.488975896217, 1.000000000000e+00, 1.665044106403e-04),
    (1000.0, 0.8, 3.488975896217, 2.178295024462e+00, 3.626957292487e-04),
    (1000.0, 0.6, 3.488975896217, 5.943262877214e+00, 9.895794826507e-04),
    (1000.0, 0.45, 3.488975896217, 1.621560588947e+01, 2.699969901801e-03),
]


@pytest.mark.parametrize("re_p,alpha,chi,factor,force", DI_FELICE_TABLE)
def test_di_felice_against_values_tabulated_by_hand(re_p, alpha, chi, factor, force):
    """The tabulated values have 13 significant digits: 1e-11 relative is their rounding."""
    u = re_p * NU / D
    assert di_felice_exponent(re_p) == pytest.approx(chi, rel=1e-11)
    f_df = drag_force(np.array([[u, 0.0]]), D, RHO, NU, "di_felice", voidage=np.array([alpha]))
    f_ref = drag_force(np.array([[u, 0.0]]), D, RHO, NU, "reference")
    assert f_df[0, 0] == pytest.approx(force, rel=1e-11)
    assert f_df[0, 0] / f_ref[0, 0] == pytest.approx(factor, rel=1e-11)
    assert f_df[0, 1] == 0.0


def test_di_felice_exponent_minimum():
    # chi has its minimum 3.05 at log10 Re_p = 1.5 and tends to 3.7 far from it.
    assert di_felice_exponent(10**1.5) == pytest.approx(3.05, rel=1e-14)
    assert di_felice_exponent(np.array([1e-6, 1e9])) == pytest.approx([3.7, 3.7], abs=1e-6)


def test_drag_law_is_validated():
    with pytest.raises(ValueError, match="reference.*di_felice"):
        drag_force(np.zeros((1, 2)), D, RHO, NU, "stokes")
    with pytest.raises(ValueError, match="voidage"):
        drag_force(np.zeros((1, 2)), D, RHO, NU, "di_felice")
    with pytest.raises(ValueError, match=r"\(0, 1\]"):
        drag_force(np.zeros((1, 2)), D, RHO, NU, "di_felice", voidage=0.0)
    with pytest.raises(TypeError):
        drag_force(np.zeros((1, 2)), D, RHO, NU, 1)
    with pytest.raises(ValueError, match="shape"):
        drag_force(np.zeros(2), D, RHO, NU)


def _fixed_point_settling_velocity(d, s, nu, g, c_d_inf=0.4):
    """Independent solution: iterate w = sqrt(4 (s - 1) g d / (3 C_D(w d / nu)))."""
    w = 1.0
    for _ in range(200):
        c_d = c_d_inf + 24.0 * nu / (w * d)
        w = np.sqrt(4.0 * (s - 1.0) * g * d / (3.0 * c_d))
    return w


def test_terminal_velocity_of_the_flume_beads():
    w = terminal_velocity(D, 2.6, RHO, NU, G)
    assert w == pytest.approx(_fixed_point_settling_velocity(D, 2.6, NU, G), rel=1e-10)
    assert abs(w - 0.5) < 0.02  # hand check: Newton regime, sqrt(4 * 1.6 g d / (3 * 0.4)) = 0.51 m/s
    # The force balance itself.
    weight = 1.6 * RHO * A_3 * D**3 * G
    assert drag_force(np.array([[0.0, w]]), D, RHO, NU)[0, 1] == pytest.approx(weight, rel=1e-10)


def test_terminal_velocity_tends_to_stokes_for_fine_grains():
    d = 2.0e-5
    w = terminal_velocity(d, 2.6, RHO, NU, G)
    stokes = 1.6 * G * d**2 / (18.0 * NU)
    assert w == pytest.approx(stokes, rel=1e-3)


def test_terminal_velocity_is_lower_in_a_dense_suspension():
    w_single = terminal_velocity(D, 2.6, RHO, NU, G, "di_felice")
    w_dense = terminal_velocity(D, 2.6, RHO, NU, G, "di_felice", voidage=0.6)
    assert w_single == pytest.approx(terminal_velocity(D, 2.6, RHO, NU, G), rel=1e-12)
    assert w_dense < 0.5 * w_single
    with pytest.raises(ValueError, match="density_ratio"):
        terminal_velocity(D, 0.9, RHO, NU, G)
