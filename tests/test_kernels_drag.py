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


def test_di_felice_voidage_factor():
    rng = np.random.default_rng(5)
    u_rel = rng.normal(scale=0.5, size=(40, 2))
    eps = rng.uniform(0.4, 1.0, 40)
    re_p = np.linalg.norm(u_rel, axis=1) * D / NU
    chi = 3.7 - 0.65 * np.exp(-0.5 * (1.5 - np.log10(re_p)) ** 2)
    expected = drag_force(u_rel, D, RHO, NU) * (eps ** (-chi))[:, None]
    np.testing.assert_allclose(drag_force(u_rel, D, RHO, NU, "di_felice", voidage=eps), expected, rtol=1e-13)
    # chi has its minimum 3.05 at log10 Re_p = 1.5.
    assert di_felice_exponent(10**1.5) == pytest.approx(3.05, rel=1e-14)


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
