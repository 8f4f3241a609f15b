"""Tests of coupling.kernels.drag: drag laws and terminal velocity."""

import warnings

import numpy as np
import pytest

from coupling.kernels.drag import (
    A_2,
    A_3,
    DragLaw,
    di_felice_exponent,
    drag_coefficient,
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


def test_di_felice_with_no_grains_around_is_the_dallavalle_single_particle_law():
    rng = np.random.default_rng(4)
    u_rel = rng.normal(scale=0.5, size=(40, 2))
    speed = np.linalg.norm(u_rel, axis=1)
    re = speed * D / NU
    c_d = (0.63 + 4.8 / np.sqrt(re)) ** 2  # Dallavalle
    expected = (0.5 * RHO * c_d * A_2 * D**2 * speed)[:, None] * u_rel
    np.testing.assert_allclose(drag_force(u_rel, D, RHO, NU, "di_felice", voidage=np.ones(40)), expected,
                               rtol=1e-13)
    np.testing.assert_allclose(drag_force(u_rel, D, RHO, NU, DragLaw("di_felice"), voidage=1.0), expected,
                               rtol=1e-13)


# Di Felice (1994) in its superficial form (DESIGN 4.1, as in CFDEMcoupling):
#     F = 1/2 rho C_D(Re_s) A_2 d^2 |u_r| u_r alpha^(2 - chi),   Re_s = alpha |u_r| d / nu,
#     C_D = (0.63 + 4.8 Re_s^(-1/2))^2,   chi = 3.7 - 0.65 exp(-(1.5 - log10 Re_s)^2 / 2),
# with u_r the interstitial relative velocity. (It replaces the interstitial form
# F_ref(u_r) alpha^(-chi) with C_D = 0.4 + 24/Re, issue 11.)
# Tabulated once with a pocket-calculator evaluation of the lines above (Python's math module,
# scalar floats, the formula as written, not the code's rearranged form), for d = 5 mm,
# rho = 1000 kg/m3, nu = 1e-6 m2/s, u_r = Re nu/d along x, Re = |u_r| d/nu.
# Hand check of one row (Re = 100, alpha = 0.6): Re_s = 60, log10 60 = 1.7781513,
# chi = 3.7 - 0.65 exp(-0.0773680/2) = 3.7 - 0.65 * 0.9620548 = 3.0746645;
# C_D = (0.63 + 4.8/7.7459667)^2 = 1.2496773^2 = 1.5616934;
# 0.6^(2 - 3.0746645) = exp(1.0746645 * 0.5108256) = 1.7314848;
# F = 0.5 * 1000 * 1.5616934 * (pi/4) * 2.5e-5 * 0.02^2 * 1.7314848 = 1.061863e-5 N.
DI_FELICE_TABLE = [
    # Re,    alpha, Re_s,                chi,            C_D,                F [N]
    (1.0, 1.0, 1.0000000000000e+00, 3.488975896217, 2.948490000000e+01, 1.157869315398e-08),
    (1.0, 0.8, 8.0000000000000e-01, 3.518380912492, 3.595876956396e+01, 1.981577317278e-08),
    (1.0, 0.6, 6.0000000000000e-01, 3.552387469343, 4.660483442595e+01, 4.044697756012e-08),
    (1.0, 0.45, 4.5000000000000e-01, 3.581884807814, 6.061272608528e+01, 8.417857289442e-08),
    (1.0, 0.36, 3.6000000000000e-01, 3.601703111001, 7.447690000000e+01, 1.502287805604e-07),
    (10**1.5, 1.0, 3.1622776601684e+01, 3.050000000000, 2.200992160094e+00, 8.643276000951e-07),
    (10**1.5, 0.8, 2.5298221281347e+01, 3.053045098807, 2.510085308024e+00, 1.246806281553e-06),
    (10**1.5, 0.6, 1.8973665961010e+01, 3.065800274651, 2.999683523965e+00, 2.030400827170e-06),
    (10**1.5, 0.45, 1.4230249470758e+01, 3.087933104698, 3.619251951201e+00, 3.388131747042e-06),
    (10**1.5, 0.36, 1.1384199576606e+01, 3.110933766863, 4.213263347827e+00, 5.147507940125e-06),
    (100.0, 1.0, 1.0000000000000e+02, 3.126377013320, 1.232100000000e+00, 4.838445385610e-06),
    (100.0, 0.8, 8.0000000000000e+01, 3.100718406247, 1.361086956396e+00, 6.833078229466e-06),
    (100.0, 0.6, 6.0000000000000e+01, 3.074664501167, 1.561693442595e+00, 1.061863391102e-05),
    (100.0, 0.45, 4.5000000000000e+01, 3.057584477457, 1.810482608528e+00, 1.654288708567e-05),
    (100.0, 0.36, 3.6000000000000e+01, 3.051029424740, 2.044900000000e+00, 2.350017454774e-05),
    (1000.0, 1.0, 1.0000000000000e+03, 3.488975896217, 6.111945528870e-01, 2.400155396580e-04),
    (1000.0, 0.8, 8.0000000000000e+02, 3.457101998796, 6.395290906308e-01, 3.476385770680e-04),
    (1000.0, 0.6, 6.0000000000000e+02, 3.412812000032, 6.822085660725e-01, 5.513249282554e-04),
    (1000.0, 0.45, 4.5000000000000e+02, 3.365705342573, 7.332054541744e-01, 8.568308510507e-04),
    (1000.0, 0.36, 3.6000000000000e+02, 3.327928933009, 7.796575881450e-01, 1.188947129036e-03),
]


@pytest.mark.parametrize("re,alpha,re_s,chi,c_d,force", DI_FELICE_TABLE)
def test_di_felice_against_values_tabulated_by_hand(re, alpha, re_s, chi, c_d, force):
    """The tabulated values have 13 significant digits: 1e-11 relative is their rounding."""
    u = re * NU / D
    assert alpha * u * D / NU == pytest.approx(re_s, rel=1e-12)
    assert di_felice_exponent(re_s) == pytest.approx(chi, rel=1e-11)
    f_df = drag_force(np.array([[u, 0.0]]), D, RHO, NU, "di_felice", voidage=np.array([alpha]))
    assert f_df[0, 0] == pytest.approx(force, rel=1e-11)
    # and the formula written out once more with the tabulated C_D and chi
    assert f_df[0, 0] == pytest.approx(0.5 * RHO * c_d * A_2 * D**2 * u * u * alpha ** (2.0 - chi), rel=1e-11)
    assert f_df[0, 1] == 0.0


def test_di_felice_coefficient_is_the_force_over_the_relative_speed():
    rng = np.random.default_rng(8)
    u_rel = rng.normal(scale=0.2, size=(30, 3))
    alpha = rng.uniform(0.36, 1.0, 30)
    beta = drag_coefficient(u_rel, D, RHO, NU, "di_felice", voidage=alpha)
    force = drag_force(u_rel, D, RHO, NU, "di_felice", voidage=alpha)
    np.testing.assert_allclose(beta, np.linalg.norm(force, axis=1) / np.linalg.norm(u_rel, axis=1), rtol=1e-13)
    assert np.all(beta > 0.0)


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
    # the isolated grain: (sigma - rho) A_3 d^3 g = 1/2 rho C_D A_2 d^2 w^2, Dallavalle C_D(w d/nu)
    balance = lambda w: 1.6 * RHO * A_3 * D**3 * G - 0.5 * RHO * (0.63 + 4.8 / np.sqrt(w * D / NU))**2 * A_2 * D**2 * w * w  # noqa: E731
    assert abs(balance(w_single)) <= 1e-9 * 1.6 * RHO * A_3 * D**3 * G
    # hindered settling: the superficial slip alpha w of a fluidised bed at alpha = 0.6 lies
    # near Richardson & Zaki's alpha^n w_t, n = 2.4 at Re ~ 10^3 (0.29 w_t); Di Felice's law
    # gives 0.38 w_t here (within 40 % of it, the scatter of the correlations)
    assert 0.6 ** 2.4 * w_single < 0.6 * w_dense < 1.4 * 0.6 ** 2.4 * w_single
    with pytest.raises(ValueError, match="density_ratio"):
        terminal_velocity(D, 0.9, RHO, NU, G)
