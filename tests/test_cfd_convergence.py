"""Observed order of convergence of the fluid solver on a manufactured solution (cfd only).

The 1DV momentum equation of ``cfd.solver.FlowModel`` (nx = 1, clear of grains, C = 0):

    dU/dt = g sin(theta) + d/dy((nu + nu_t) dU/dy) + F_x/rho,

with a prescribed eddy viscosity nu_t(y) = nu_0 (1 + y/h) (set through k and eps, since the
solver forms nu_t = C_mu k^2/eps) and the manufactured steady solution

    U(y) = A (1 - cos(pi y/h)),   U'(0) = U'(h) = 0,

held by the source F_x/rho = -g sin(theta) - d/dy(Gamma U') evaluated at the cell centres:
d/dy(Gamma U') = (nu_0/h) A (pi/h) sin(pi y/h) + Gamma A (pi/h)^2 cos(pi y/h).
One implicit step with dt = 1e6 h^2/nu_0 from the exact solution reaches the steady discrete
solution (the time term weighs 1e-6 of the diffusion). The boundaries: the lid is the
rigid lid (zero stress, as U'(h) = 0); the bed is the rough-wall function, with k_s = 1e-5 m,
whose stress kappa^2 U_1^2/ln^2(30 y_1/k_s) is O(y_1^4) for this U (U_1 ~ y_1^2): below
1e-5 of the bed-cell flux on the coarsest grid, far below the second-order error.

With (nearly) zero stress at both ends the problem is a Neumann problem: the wall drag, tiny
here, is all that fixes the additive constant of U, and it fixes it from the O(dy^2) residue
of the discrete source integral divided by that tiny drag coefficient. The constant is a
property of this degenerate boundary, not of the scheme, so the error is measured on the
zero-mean part: e = max |(U_h - <U_h>) - (U - <U>)| over the centres, <.> the dy-weighted
mean. Everything else (the variable diffusivity, its face interpolation, the stretched
spacing, the source, the wall flux) is in it.

Finite volumes with centred fluxes are second order: on uniform grids of 16, 32 and 64 cells
the error e (max over the centres) must fall as dy^2, and the observed order
p = log2(e_N / e_2N) of both pairs must be >= 1.8. The margin 0.2 allows the higher-order
terms still present at 16 cells (a relative contribution of order (pi/16)^2 = 4 % to the
error, i.e. about 0.06 in p) with a factor three to spare; a first-order error anywhere
(a face diffusivity or a gradient off by O(dy)) gives p ~ 1 and fails.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cfd.config import FlowConfig
from cfd.grid import Grid
from cfd.solver import FlowModel
from cfd.state import FlowState, Sources

H = 0.04  # depth [m]
A = 0.5  # amplitude of the manufactured velocity [m/s]
NU_0 = 1.0e-4  # eddy viscosity scale [m2/s]
K_VALUE = 1.0e-3  # any k [m2/s2]: eps follows from nu_t


def manufactured(y):
    return A * (1.0 - np.cos(np.pi * y / H))


def eddy_viscosity_profile(y):
    return NU_0 * (1.0 + y / H)


def max_error(ny: int, stretching: float = 1.0) -> float:
    config = FlowConfig(slope=0.01, depth=H, roughness=1.0e-5, surface="symmetry")
    grid = Grid(length_x=0.1, nx=1, depth=H, ny=ny, stretching=stretching)
    y = grid.y_centres
    nu = config.viscosity
    gamma = nu + eddy_viscosity_profile(y)
    kpi = np.pi / H
    flux_derivative = (NU_0 / H) * A * kpi * np.sin(kpi * y) + gamma * A * kpi ** 2 * np.cos(kpi * y)
    f_x = config.density * (-config.gravity * config.slope - flux_derivative)
    shape = (ny, 1)
    k = np.full(shape, K_VALUE)
    eps = config.constants.C_mu * k ** 2 / eddy_viscosity_profile(y)[:, None]
    exact = manufactured(y)[:, None]
    state = FlowState(U=exact.copy(), V=np.zeros((ny + 1, 1)), k=k, eps=eps, P=np.zeros(shape), time=0.0)
    model = FlowModel(grid, config, state)
    np.testing.assert_allclose(model.eddy_viscosity()[:, 0], eddy_viscosity_profile(y), rtol=1e-12)
    zeros = np.zeros(shape)
    with np.errstate(over="ignore", invalid="ignore"):  # the k-eps step after it is not looked at
        new = model.advance(1.0e6 * H ** 2 / NU_0, Sources(F_x=f_x[:, None], F_y=zeros, S_k=zeros, C=zeros))
    return zero_mean_error(grid, new.U[:, 0], exact[:, 0])


def zero_mean_error(grid, U, exact) -> float:
    """max |(U - <U>) - (U_exact - <U_exact>)| over the centres, <.> the dy-weighted mean."""
    def centred(u):
        return u - np.sum(u * grid.dy) / np.sum(grid.dy)
    return float(np.max(np.abs(centred(U) - centred(exact))))


def observed_orders(errors):
    return [math.log2(errors[i] / errors[i + 1]) for i in range(len(errors) - 1)]


def test_momentum_equation_converges_at_second_order_on_uniform_grids():
    errors = [max_error(ny) for ny in (16, 32, 64)]
    orders = observed_orders(errors)
    assert min(orders) >= 1.8, (errors, orders)
    assert errors[0] < 0.01 * A, errors  # the manufactured solution is resolved at all


def test_momentum_equation_converges_at_second_order_on_stretched_grids():
    """Geometric grids refined as one smooth mapping: the ratio of neighbouring cells goes
    from 1.08 on 16 cells to 1.08^(1/2) on 32 and 1.08^(1/4) on 64 (each cell split in two
    by the same mapping, up to the geometric rounding), so the grid stays smooth."""
    errors = [max_error(ny, 1.08 ** (16 / ny)) for ny in (16, 32, 64)]
    orders = observed_orders(errors)
    assert min(orders) >= 1.8, (errors, orders)


@pytest.mark.parametrize("ny", [16])
def test_a_first_order_error_is_seen(ny):
    """The measure can fail: the same solution with the source shifted by half a cell (a
    first-order error of the right-hand side) converges at order about 1."""
    def shifted_error(n):
        config = FlowConfig(slope=0.01, depth=H, roughness=1.0e-5, surface="symmetry")
        grid = Grid(length_x=0.1, nx=1, depth=H, ny=n)
        y = grid.y_centres + 0.5 * grid.dy  # evaluated at the upper faces: O(dy) off
        gamma = config.viscosity + eddy_viscosity_profile(y)
        kpi = np.pi / H
        flux_derivative = (NU_0 / H) * A * kpi * np.sin(kpi * y) + gamma * A * kpi ** 2 * np.cos(kpi * y)
        f_x = config.density * (-config.gravity * config.slope - flux_derivative)
        shape = (n, 1)
        k = np.full(shape, K_VALUE)
        eps = config.constants.C_mu * k ** 2 / eddy_viscosity_profile(grid.y_centres)[:, None]
        exact = manufactured(grid.y_centres)[:, None]
        model = FlowModel(grid, config, FlowState(U=exact.copy(), V=np.zeros((n + 1, 1)), k=k, eps=eps,
                                                  P=np.zeros(shape), time=0.0))
        zeros = np.zeros(shape)
        with np.errstate(over="ignore", invalid="ignore"):
            new = model.advance(1.0e6 * H ** 2 / NU_0, Sources(F_x=f_x[:, None], F_y=zeros, S_k=zeros, C=zeros))
        return zero_mean_error(grid, new.U[:, 0], exact[:, 0])

    orders = observed_orders([shifted_error(n) for n in (ny, 2 * ny, 4 * ny)])
    assert max(orders) < 1.3, orders
