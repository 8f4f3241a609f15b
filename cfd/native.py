"""The compiled loops of the 1DV fluid step (``cfd._native``, C), and whether they are used.

:class:`cfd.solver.FlowModel`'s step is written in numpy, and that is its definition. On a grid
of one column (nx = 1, the 1DV model of every built-in case) its arrays hold a few dozen
numbers, and numpy's cost per call sets its time (0.36-0.37 ms per step in
``benchmarks/bench_cfd.py --nx 1 --ny 32 --loops numpy``, more right after a DEM run, when the
interpreter's code and data are out of the caches); ``_native.c`` holds the same loops
compiled (0.07 ms), with the same floating-point operations in the same order (it says where
the C library's log and pow may differ from numpy's in the last bit): the momentum predictor
(``momentum_1dv``), the momentum terms of a state (``momentum_terms_1dv``) and k and eps
(``complete_1dv``). The step calls them when ``enabled`` and nx = 1. ``state.Sources`` checks
its fields in one compiled loop when ``enabled`` (``sources_pass``; 18 us in numpy's four
reductions for a column of 32 cells, warm), and ``state.FlowState`` its own (``state_pass``).

The extension is built by ``pip install`` with bedload's other compiled loops (``setup.py``,
optional). ``enabled`` is True when it is built; ``coupling.kernels.native`` sets it with its
own switch (``BEDLOAD_KERNELS``), so that one choice covers every compiled loop of a run.
``tests/test_cfd_native.py`` bounds the difference from the numpy step.
"""

from __future__ import annotations

import numpy as np

try:
    from cfd import _native
except ImportError:  # no C compiler at install time: the numpy step
    _native = None

#: Whether the compiled loop is built.
available = _native is not None
#: Whether the 1DV step uses it.
enabled = available

#: The scalars of ``_native.complete_1dv``, in the order of its enum.
PARAMETERS = ("dt", "nu", "sigma_k", "sigma_eps", "C1", "C2", "C3", "kappa", "y1", "wall_log",
              "buoyancy", "S_c", "sqrt_C_mu", "kappa_y1", "C_mu_34", "length_max", "surface_length",
              "top_half_dy", "k_floor", "eps_floor", "smooth_E", "sublayer_y_plus", "smooth_wall",
              "damped_surface", "smooth_iterations")


def geometry(dy, dyc, heights, face_heights, face_weight, log_y, eps_weight, gradient) -> np.ndarray:
    """The grid's numbers the loop reads, in one buffer (the order of ``_native.c``'s
    ``geometry_of``): per-cell and per-face columns of the step, and the coefficients
    (below, centre, above, h) of ``kepsilon.concentration_gradient``."""
    below, centre, above, h = gradient
    parts = (dy, dyc, heights, face_heights, face_weight, log_y, eps_weight, below, centre, above, h)
    return np.ascontiguousarray(np.concatenate([np.ravel(np.asarray(a, dtype=float)) for a in parts]))


def parameters(values: dict) -> np.ndarray:
    """The scalars of the loop, in ``PARAMETERS`` order, from a dict of them."""
    return np.array([float(values[name]) for name in PARAMETERS])


def complete_1dv(geometry_buffer: np.ndarray, parameter_buffer: np.ndarray, k, eps, U, nu_t, C, S_k, fraction
                 ) -> tuple[np.ndarray, np.ndarray, float, int]:
    """k, eps (ny, 1) of the step, the wall function's u* of ``U[0]`` and 0; or, when a
    tridiagonal system is singular, info > 0 (``_native.c``: which system and dgtsv's info)."""
    ny = k.shape[0]
    k_new = np.empty((ny, 1))
    eps_new = np.empty((ny, 1))
    work = np.empty(12 * ny)
    contiguous = np.ascontiguousarray
    u_star, info = _native.complete_1dv(geometry_buffer, parameter_buffer, contiguous(k, dtype=float),
                                        contiguous(eps, dtype=float), contiguous(U, dtype=float),
                                        contiguous(nu_t, dtype=float), contiguous(C, dtype=float),
                                        contiguous(S_k, dtype=float), contiguous(fraction, dtype=float),
                                        k_new, eps_new, work)
    return k_new, eps_new, u_star, info


def momentum_1dv(dt: float, density: float, g_slope: float, dy, dyc, U, gamma_corner, c_wall: float, C, F_x, K,
                 U_p) -> tuple[np.ndarray, np.ndarray, int]:
    """U (ny, 1) of the momentum predictor of a 1DV step, the force the equation applied
    (ny, 1) [N/m3] and dgtsv's info (0: solved)."""
    ny = U.shape[0]
    U_new = np.empty((ny, 1))
    force_x = np.empty((ny, 1))
    contiguous = np.ascontiguousarray
    info = _native.momentum_1dv(dt, density, g_slope, contiguous(dy, dtype=float), contiguous(dyc, dtype=float),
                                contiguous(U, dtype=float), contiguous(gamma_corner, dtype=float), c_wall,
                                contiguous(C, dtype=float), contiguous(F_x, dtype=float), contiguous(K, dtype=float),
                                contiguous(U_p, dtype=float), U_new, force_x, np.empty(3 * ny))
    return U_new, force_x, info


def momentum_terms_1dv(viscosity: float, nu_t, U1, u_star) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gamma (ny, 1), its log mean at the interior y-faces (ny - 1, 1) and the wall drag
    coefficient (1,) of ``solver.FlowModel.momentum_terms`` on one column."""
    ny = nu_t.shape[0]
    gamma = np.empty((ny, 1))
    corner = np.empty((ny - 1, 1))
    c_wall = _native.momentum_terms_1dv(viscosity, np.ascontiguousarray(nu_t, dtype=float), float(U1[0]),
                                        float(u_star[0]), gamma, corner)
    return gamma, corner, np.array([c_wall])


def state_pass(U: np.ndarray, V: np.ndarray, k: np.ndarray, eps: np.ndarray, P: np.ndarray) -> bool:
    """Whether the C-contiguous float64 fields of a ``state.FlowState`` pass its checks of their
    values: every value finite, every k and eps > 0 (``FlowState.__post_init__``, which says
    what fails when one does not)."""
    return _native.state_pass(U, V, k, eps, P)


def sources_pass(block: np.ndarray, c_row: int, k_row: int, max_solid_fraction: float) -> bool:
    """Whether the C-contiguous float64 source block (rows, ny, nx) of ``state.Sources`` passes
    its checks: every value finite, row ``c_row`` (C) in [0, ``max_solid_fraction``], row
    ``k_row`` (K) >= 0 (``Sources._install``, which says what fails when one does not)."""
    return _native.sources_pass(block, block.shape[0], c_row, k_row, max_solid_fraction)
