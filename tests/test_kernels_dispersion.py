"""Tests of coupling.kernels.dispersion: eddy fluctuations seen by grains and the particle k source."""

import numpy as np
import pytest

from coupling.config.settings import DispersionConfig
from coupling.kernels.dispersion import (
    EddyDispersion,
    correlated_fluctuations,
    eddy_lifetime,
    particle_turbulence_source,
)
from coupling.kernels.drag import drag_force

K = 0.01          # m^2/s^2
EPS = 0.05        # m^2/s^3, so 2 * 0.15 k/eps = 0.06 s
STRESS = 0.003    # nu_t dU/dy [m^2/s^2], gamma = 0.003 / (1.052 * 0.581 * 0.01) = 0.49
NU_T = 1.0e-4


def uniform_turbulence(n, k=K, eps=EPS, stress=STRESS):
    return np.full(n, k), np.full(n, eps), np.full(n, NU_T), np.full(n, stress / NU_T)


def test_sampled_statistics_follow_the_case_coefficients_at_several_heights():
    """Grains at five heights of an open-channel profile (Nezu's k = 4.78 u*^2 exp(-2 y/h),
    -<uv> = u*^2 (1 - y/h)), with coefficients of a case that are not the defaults
    (c_u = 1.2, c_v = 0.7), all sampled in one call. Per height, the sampled sigma_u, sigma_v
    and -<u'v'> against c_u sqrt(k), c_v sqrt(k) and nu_t dU/dy, within 4 standard errors:
    1/sqrt(2N) for a standard deviation, sqrt(1 + gamma^2)/(gamma sqrt(N)) for <u'v'> with
    gamma = -<uv>/(sigma_u sigma_v) (0.15 to 0.34 here, none clipped)."""
    from coupling.config.case import Case

    case = Case().replace(dispersion={"c_u": 1.2, "c_v": 0.7})
    c_u, c_v = case.dispersion.c_u, case.dispersion.c_v
    u_star, n = 0.1, 200_000
    heights = np.array([0.1, 0.3, 0.5, 0.7, 0.9])  # y/h
    k_h = 4.78 * u_star**2 * np.exp(-2 * heights)
    stress_h = u_star**2 * (1 - heights)
    nu_t_h = 0.41 * u_star * heights * 0.04 * (1 - heights)  # any positive eddy viscosity
    which = np.repeat(np.arange(heights.size), n)
    ids = np.random.default_rng(0).permutation(which.size) + 1
    dispersion = EddyDispersion(seed=2024, parameters=case.dispersion)
    u, v = dispersion.sample(ids, k_h[which], np.full(which.size, EPS), nu_t_h[which],
                             (stress_h / nu_t_h)[which], dt=1e-3)
    for h in range(heights.size):
        at = which == h
        su, sv = c_u * np.sqrt(k_h[h]), c_v * np.sqrt(k_h[h])
        gamma = stress_h[h] / (su * sv)
        assert 0.1 < gamma < 0.99
        tol_sigma = 4 / np.sqrt(2 * n)
        tol_stress = 4 * np.sqrt(1 + gamma**2) / (gamma * np.sqrt(n))
        assert np.std(u[at]) == pytest.approx(su, rel=tol_sigma), heights[h]
        assert np.std(v[at]) == pytest.approx(sv, rel=tol_sigma), heights[h]
        assert -np.mean(u[at] * v[at]) == pytest.approx(stress_h[h], rel=tol_stress), heights[h]
        assert abs(np.mean(u[at])) < 4 * su / np.sqrt(n)


def test_correlation_is_clipped():
    rng = np.random.default_rng(1)
    r_u, r_2 = rng.standard_normal((2, 100_000))
    k, _, nu_t, _ = uniform_turbulence(r_u.size)
    # Negative shear: gamma clipped to 0, the components are uncorrelated.
    u, v = correlated_fluctuations(r_u, r_2, k, nu_t, np.full(r_u.size, -10.0))
    assert abs(np.corrcoef(u, v)[0, 1]) < 0.02
    # Excessive stress: gamma clipped to 0.99.
    u, v = correlated_fluctuations(r_u, r_2, k, nu_t, np.full(r_u.size, 1e3))
    np.testing.assert_allclose(v, 0.581 * np.sqrt(K) * (-0.99 * r_u + np.sqrt(1 - 0.99**2) * r_2), rtol=1e-13)
    # No turbulence: no fluctuation, no NaN.
    u, v = correlated_fluctuations(r_u[:5], r_2[:5], np.zeros(5), np.zeros(5), np.ones(5))
    assert np.all(u == 0.0) and np.all(v == 0.0)


def test_draw_is_held_for_the_eddy_lifetime():
    n = 50
    ids = np.arange(1, n + 1) * 3  # non-contiguous ids
    lifetime = eddy_lifetime(K, EPS)
    assert lifetime == pytest.approx(2 * 0.15 * K / EPS)
    dt = lifetime / 7.5  # held for ceil(7.5) = 8 calls
    dispersion = EddyDispersion(seed=5)
    turbulence = uniform_turbulence(n)
    history = np.array([dispersion.sample(ids, *turbulence, dt=dt)[0] for _ in range(24)])
    changes = np.flatnonzero(np.any(history[1:] != history[:-1], axis=1)) + 1
    np.testing.assert_array_equal(changes, [8, 16])
    assert np.all(history[8] != history[7])


def test_redraw_every_step_option_and_rescaling_with_local_turbulence():
    n = 20
    ids = np.arange(1, n + 1)
    turbulence = uniform_turbulence(n)
    every = EddyDispersion(seed=6, parameters=DispersionConfig(redraw_every_step=True))
    first = every.sample(ids, *turbulence, dt=1e-4)[0]
    second = every.sample(ids, *turbulence, dt=1e-4)[0]
    assert np.all(first != second)
    # Held draws are rescaled with the current k.
    held = EddyDispersion(seed=6)
    u1, v1 = held.sample(ids, *turbulence, dt=1e-4)
    u2, v2 = held.sample(ids, *uniform_turbulence(n, k=4 * K, stress=4 * STRESS), dt=1e-4)
    np.testing.assert_allclose(u2, 2 * u1, rtol=1e-14)
    np.testing.assert_allclose(v2, 2 * v1, rtol=1e-14)


def test_same_seed_same_output_and_independent_of_id_order():
    n = 1000
    ids = np.arange(1, n + 1) * 7 + 3
    turbulence = uniform_turbulence(n)
    a = EddyDispersion(seed=11).sample(ids, *turbulence, dt=1e-3)
    b = EddyDispersion(seed=11).sample(ids, *turbulence, dt=1e-3)
    c = EddyDispersion(seed=12).sample(ids, *turbulence, dt=1e-3)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.any(a[0] == c[0])
    order = np.random.default_rng(3).permutation(n)
    shuffled = EddyDispersion(seed=11).sample(ids[order], *turbulence, dt=1e-3)
    np.testing.assert_array_equal(shuffled[0], a[0][order])
    np.testing.assert_array_equal(shuffled[1], a[1][order])


def test_new_grains_join_and_ids_are_validated():
    dispersion = EddyDispersion(seed=1)
    dispersion.sample(np.array([5, 2]), *uniform_turbulence(2), dt=1e-3)
    u_old = dispersion.sample(np.array([5, 2]), *uniform_turbulence(2), dt=1e-3)[0]
    u_new = dispersion.sample(np.array([2, 100_000, 5]), *uniform_turbulence(3), dt=1e-3)[0]
    assert u_new[0] == u_old[1] and u_new[2] == u_old[0] and u_new[1] != 0.0
    with pytest.raises(ValueError, match="positive"):
        dispersion.sample(np.array([0, 1]), *uniform_turbulence(2), dt=1e-3)
    with pytest.raises(ValueError, match="unique"):
        EddyDispersion(seed=1).sample(np.array([3, 3]), *uniform_turbulence(2), dt=1e-3)
    with pytest.raises(ValueError, match="lifetime_factor"):
        DispersionConfig(lifetime_factor=0.0)


def test_state_dict_round_trip_continues_bit_exactly():
    rng = np.random.default_rng(8)
    ids = rng.permutation(300) + 10
    dt = eddy_lifetime(K, EPS) / 3.3

    def turbulence(step):
        k = K * (1 + 0.5 * np.sin(step + ids))
        return k, np.full(ids.size, EPS), np.full(ids.size, NU_T), np.full(ids.size, 0.3 * k[0] / NU_T)

    original = EddyDispersion(seed=99)
    for step in range(5):
        original.sample(ids, *turbulence(step), dt=dt)
    state = original.state_dict()
    assert all(isinstance(state[key], np.ndarray) for key in ("ids", "r_u", "r_2", "remaining_lifetime"))
    # A copy through plain arrays, as a checkpoint would store them.
    saved = {key: (value.copy() if isinstance(value, np.ndarray) else value) for key, value in state.items()}
    expected = [original.sample(ids, *turbulence(step), dt=dt) for step in range(5, 15)]
    resumed = EddyDispersion(seed=0)
    resumed.load_state_dict(saved)
    for step, (u, v) in zip(range(5, 15), expected):
        u_r, v_r = resumed.sample(ids, *turbulence(step), dt=dt)
        np.testing.assert_array_equal(u_r, u)
        np.testing.assert_array_equal(v_r, v)


def test_particle_turbulence_source_is_a_sink():
    n = 20_000
    rng = np.random.default_rng(21)
    ids = np.arange(1, n + 1)
    u, v = EddyDispersion(seed=4).sample(ids, *uniform_turbulence(n), dt=1e-3)
    u_fluct = np.column_stack([u, v])
    # Grains lag the mean flow by a few cm/s to a few dm/s.
    u_rel_mean = np.column_stack([rng.uniform(0.0, 0.4, n), rng.normal(scale=0.05, size=n)])
    s = particle_turbulence_source(u_rel_mean, u_fluct, 5e-3, 1000.0, 1e-6)
    assert np.mean(s) < 0.0
    assert np.all(s <= 1e-18)
    # Definition: minus the work of the fluctuating drag.
    f_fluct = drag_force(u_rel_mean + u_fluct, 5e-3, 1000.0, 1e-6) - drag_force(u_rel_mean, 5e-3, 1000.0, 1e-6)
    np.testing.assert_allclose(s, -np.einsum("ij,ij->i", u_fluct, f_fluct), rtol=1e-13)
