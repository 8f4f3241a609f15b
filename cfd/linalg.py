"""Linear solvers of the flow model: batched tridiagonal systems and the pressure Poisson equation.

- :func:`solve_tridiagonal` solves many independent tridiagonal systems at once
  with the Thomas algorithm (Thomas 1949; e.g. Press et al., Numerical
  Recipes, section 2.4), one system per column of an (n, m) array: the loop
  runs over the n rows, numpy operations over the m columns. Without pivoting
  it is stable for the diagonally dominant matrices of implicit diffusion.
- :class:`PoissonSolver` solves the discrete pressure equation of the
  projection step on the staggered periodic-x grid,

      (phi[i+1] - 2 phi[i] + phi[i-1]) / dx^2
        + (1/dy_j) [ (phi[j+1] - phi[j]) / dyc_{j+1/2} - (phi[j] - phi[j-1]) / dyc_{j-1/2} ] = r,

  with d phi/dy = 0 at the bottom and the lid (the normal velocity is given
  there). A real FFT along x turns it into one tridiagonal system along y per
  wavenumber m, with the x-operator replaced by its eigenvalue
  -(4/dx^2) sin^2(pi m / nx). The systems do not change in time, so their
  inverses are formed once and applied as a batched matrix product, which is
  exact to round-off. Mode 0 is singular (phi is defined up to a constant);
  its pseudo-inverse picks the solution of zero dy-weighted mean.
"""

from __future__ import annotations

import logging

import numpy as np
from scipy.linalg import lapack

from cfd.grid import Grid

logger = logging.getLogger(__name__)


def solve_tridiagonal(lower: np.ndarray, diag: np.ndarray, upper: np.ndarray,
                      rhs: np.ndarray) -> np.ndarray:
    """Solve the tridiagonal systems of every column with the Thomas algorithm.

    Row j of column i reads
    ``lower[j, i] x[j-1, i] + diag[j, i] x[j, i] + upper[j, i] x[j+1, i] = rhs[j, i]``;
    ``lower[0]`` and ``upper[-1]`` are ignored.

    Parameters
    ----------
    lower, diag, upper, rhs : numpy.ndarray
        Coefficients and right-hand sides, shape (n, m); the inputs are not
        modified.

    Returns
    -------
    numpy.ndarray
        Solution x, shape (n, m), a new array.
    """
    n = diag.shape[0]
    if diag.ndim == 2 and diag.shape[1] <= _BANDED_COLUMNS and rhs.shape == diag.shape:
        # few columns (nx = 1 in the 1DV runs): the row loop below would pay numpy's
        # per-call overhead on arrays of one element; LAPACK's banded solver per column
        # is much faster there
        return _solve_banded_columns(lower, diag, upper, rhs)
    c_prime = np.empty_like(diag)
    x = np.empty(np.broadcast_shapes(diag.shape, rhs.shape), dtype=np.result_type(diag, rhs))
    inv = 1.0 / diag[0]
    c_prime[0] = upper[0] * inv
    x[0] = rhs[0] * inv
    for j in range(1, n):
        inv = 1.0 / (diag[j] - lower[j] * c_prime[j - 1])
        c_prime[j] = upper[j] * inv
        x[j] = (rhs[j] - lower[j] * x[j - 1]) * inv
    for j in range(n - 2, -1, -1):
        x[j] -= c_prime[j] * x[j + 1]
    return x


_BANDED_COLUMNS = 4


def _solve_banded_columns(lower, diag, upper, rhs) -> np.ndarray:
    """Column by column with LAPACK's tridiagonal solver (dgtsv, partial pivoting)."""
    n, m = diag.shape
    x = np.empty(diag.shape, dtype=np.result_type(diag, rhs))
    for i in range(m):
        _, _, _, x[:, i], info = lapack.dgtsv(lower[1:, i], diag[:, i], upper[:-1, i], rhs[:, i],
                                              overwrite_dl=False, overwrite_d=False, overwrite_du=False,
                                              overwrite_b=False)
        if info != 0:
            raise np.linalg.LinAlgError(f"tridiagonal system of column {i} is singular (dgtsv info {info})")
    return x


class PoissonSolver:
    """Direct solver of the pressure Poisson equation on a periodic-x grid.

    Parameters
    ----------
    grid : Grid
        The grid; the operator is built for its spacings once.
    """

    def __init__(self, grid: Grid) -> None:
        self.nx = grid.nx
        ny = grid.ny
        dy = grid.dy
        dyc = np.diff(grid.y_centres)  # spacing of interior y-faces' neighbours
        lap_y = np.zeros((ny, ny))
        for j in range(ny):
            if j > 0:
                lap_y[j, j - 1] += 1.0 / (dy[j] * dyc[j - 1])
                lap_y[j, j] -= 1.0 / (dy[j] * dyc[j - 1])
            if j < ny - 1:
                lap_y[j, j + 1] += 1.0 / (dy[j] * dyc[j])
                lap_y[j, j] -= 1.0 / (dy[j] * dyc[j])
        modes = np.arange(grid.nx // 2 + 1)
        eig_x = -(4.0 / grid.dx**2) * np.sin(np.pi * modes / grid.nx) ** 2
        inverses = np.empty((modes.size, ny, ny))
        for m, lam in enumerate(eig_x):
            a = lap_y + lam * np.eye(ny)
            inverses[m] = np.linalg.pinv(a) if m == 0 else np.linalg.inv(a)
        # real matrices, applied to the real and imaginary parts with einsum: a batched
        # complex matmul goes through a threaded BLAS, which is slow when the cores are busy
        self._inverses = np.ascontiguousarray(inverses)

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """Solve the Poisson equation for a cell field ``rhs`` of shape (ny, nx).

        ``rhs`` must have zero dy-weighted sum (it is the divergence of a
        velocity with zero normal flux at the walls). Returns phi, a new array.
        """
        rhs_hat = np.fft.rfft(rhs, axis=1)  # (ny, nm)
        inv = self._inverses
        phi_hat = (np.einsum("mij,jm->im", inv, np.ascontiguousarray(rhs_hat.real))
                   + 1j * np.einsum("mij,jm->im", inv, np.ascontiguousarray(rhs_hat.imag)))
        return np.fft.irfft(phi_hat, n=self.nx, axis=1)
