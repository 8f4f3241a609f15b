"""Which loops the exchange kernels run: compiled (``_native``, C) or numpy.

The kernels of ``exchange`` and ``drag`` are written in numpy, and that is their definition.
For the intervals of a few hundred grains that most cases have, numpy's cost per call, not
the arithmetic, sets their time (a microsecond or more for each of the dozens of operations
per kernel); ``_native.c`` holds the same loops compiled, each with the same floating-point
operations in the same order (``_native.c`` says where the C library's log, exp and pow may
differ from numpy's in the last bit). The kernels call them where they apply: the
interpolation and the projection entries on grids of one column (nx = 1, the 1DV fluid), the
stencil's projection and gather, the drag coefficients of one grain diameter, the eddy
fluctuations (``dispersion.EddyDispersion.sample``, after its draws) and the non-drag force
estimate (``coupling.coupler.grains.NonDragForces.estimate``).

The same switch covers the compiled loop of the 1DV fluid step's k and eps (``cfd.native``,
``cfd/_native.c``): ``enabled`` there is set from the choice made here, so that a run uses
either every compiled loop or none.

The extensions are built by ``pip install`` when a C compiler and the Python headers are there
(``setup.py``, optional); without them every kernel runs its numpy loop, with the same results
to round-off (``tests/test_kernels_native.py`` and ``tests/test_cfd_native.py`` state the bounds).
The environment variable ``BEDLOAD_KERNELS`` chooses: ``auto`` (default: compiled when built),
``numpy`` (always numpy), ``compiled`` (compiled, and an error when it is not built). Another
value, or ``compiled`` without the build, leaves the numpy loops in place and sets ``problem``:
``check()`` raises it (the command line and ``Coupler`` call it, so that no run starts on
loops other than the ones asked for). A run records which it used (``bedload run``'s summary and
``run.h5``: ``kernels``).
"""

from __future__ import annotations

import os

import numpy as np

from cfd import native as fluid_native

#: Environment variable that chooses the loops, and its allowed values.
ENVIRONMENT = "BEDLOAD_KERNELS"
CHOICES = ("auto", "numpy", "compiled")


def _load():
    """The compiled module (or None), a description of the choice, and what is wrong with it
    (None when nothing is)."""
    choice = os.environ.get(ENVIRONMENT, "auto").strip().lower() or "auto"
    if choice not in CHOICES:
        return None, "numpy", f"{ENVIRONMENT} = {choice!r} is not allowed: must be one of {', '.join(CHOICES)}"
    if choice == "numpy":
        return None, f"numpy ({ENVIRONMENT}=numpy)", None
    try:
        from coupling.kernels import _native
        if not fluid_native.available:
            from cfd import _native as _fluid  # noqa: F401  (raises the ImportError to report)
    except ImportError as error:
        if choice == "compiled":
            return None, "numpy", (f"{ENVIRONMENT}=compiled, but the compiled kernels are not built ({error}): "
                                   "reinstall with a C compiler and the Python headers (make install)")
        return None, "numpy (the compiled kernels are not built)", None
    return _native, "compiled", None


_native, description, problem = _load()

#: Whether the compiled loops are in use.
enabled = _native is not None
fluid_native.enabled = enabled  # the 1DV fluid step's loop, by the same choice


def check() -> None:
    """Raise ``ValueError`` when ``BEDLOAD_KERNELS`` asks for what cannot be had (``problem``)."""
    if problem is not None:
        raise ValueError(problem)


def kernels() -> str:
    """``"compiled"`` or ``"numpy"``: the loops the kernels run in this process."""
    return "compiled" if enabled else "numpy"


def interpolate_rows(y_centres: np.ndarray, stack: np.ndarray, y: np.ndarray, corrected: bytes,
                     inv_y0: float, y0: float, inv_log: float) -> np.ndarray:
    """The fields ``stack`` (m, ny) of a one-column grid at heights ``y`` (n,), shape (m, n);
    the rows flagged in ``corrected`` (m bytes) times the log-law factor (``exchange.
    interpolate_stack``; inv_y0, y0, inv_log its constants, unused when no row is flagged)."""
    stack = np.ascontiguousarray(stack, dtype=float)
    out = np.empty((stack.shape[0], y.size))
    _native.interpolate_rows(np.ascontiguousarray(y_centres, dtype=float), stack, np.ascontiguousarray(y, dtype=float),
                             corrected, out, inv_y0, y0, inv_log)
    return out


def stencil_rows(faces: np.ndarray, folded: np.ndarray, y: np.ndarray, diameter: float, y_bottom: float,
                 depth: float, capacity: int) -> tuple[np.ndarray, np.ndarray]:
    """The projection entries (cell indices, weights), shape (span, n), of grains at heights
    ``y`` on a one-column grid (``exchange._projection_entries`` with nx = 1); ``capacity``:
    the span to allocate first (grown when a grain spans more cells)."""
    y = np.ascontiguousarray(y, dtype=float)
    n = y.size
    while True:
        index = np.empty((capacity, n), dtype=np.intp)
        weight = np.empty((capacity, n))
        span = _native.stencil_rows(faces, folded, y, diameter, y_bottom, depth, index, weight)
        if span >= 0:
            return index[:span], weight[:span]
        capacity = -span


def project(index: np.ndarray, weight: np.ndarray, values: np.ndarray, n_cells: int) -> np.ndarray:
    """W.T @ values for the entries ``index``, ``weight`` (S, n) and ``values`` (n, m):
    shape (n_cells, m) (``exchange.ProjectionStencil.project``)."""
    n, m = values.shape
    out = np.empty((n_cells, m))
    _native.project(np.ascontiguousarray(index, dtype=np.intp), np.ascontiguousarray(weight, dtype=float),
                    np.ascontiguousarray(values, dtype=float), out, n, m, n_cells)
    return out


def gather(index: np.ndarray, weight: np.ndarray, fields: np.ndarray) -> np.ndarray:
    """W @ fields[c] for every flattened cell field of ``fields`` (m, n_cells): shape (m, n)
    (``exchange.ProjectionStencil.gather``)."""
    m, n = fields.shape[0], index.shape[1]
    out = np.empty((m, n))
    _native.gather(np.ascontiguousarray(index, dtype=np.intp), np.ascontiguousarray(weight, dtype=float),
                   np.ascontiguousarray(fields, dtype=float), out, n, m)
    return out


def fluctuations(ids: np.ndarray, r_u: np.ndarray, r_2: np.ndarray, remaining: np.ndarray, k, nu_t, dUdy,
                 c_u: float, c_v: float, max_correlation: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(u', v') of the grains ``ids`` (unique, inside the per-id arrays) from their held draws
    and the turbulence at them, and their lifetimes ``remaining`` counted down by ``dt`` in
    place (``dispersion.EddyDispersion.sample`` after its draws)."""
    n = ids.size
    u, v = np.empty(n), np.empty(n)
    _native.fluctuations(np.ascontiguousarray(ids, dtype=np.intp), r_u, r_2, remaining,
                         np.ascontiguousarray(k, dtype=float), np.ascontiguousarray(nu_t, dtype=float),
                         np.ascontiguousarray(dUdy, dtype=float), c_u, c_v, max_correlation, dt, u, v)
    return u, v


def non_drag_forces(ids: np.ndarray, velocity: np.ndarray, mass: np.ndarray, drag: np.ndarray,
                    force: np.ndarray | None, gravity: np.ndarray, stored: np.ndarray, seen: np.ndarray,
                    interval_index: int, interval: float, tolerance: float) -> np.ndarray:
    """The non-drag force (n, 3) [N] of ``coupler.grains.NonDragForces.estimate`` after its
    per-id arrays ``stored`` (velocities, float64) and ``seen`` (int64) have grown; records
    the grains' velocities and interval in them."""
    if stored.dtype != np.float64 or seen.dtype != np.int64 or not (stored.flags.c_contiguous and seen.flags.c_contiguous):
        raise TypeError("non_drag_forces: stored must be contiguous float64 and seen contiguous int64")
    out = np.empty((ids.size, 3))
    contiguous = np.ascontiguousarray
    _native.non_drag_forces(contiguous(ids, dtype=np.intp), contiguous(velocity, dtype=float),
                            contiguous(mass, dtype=float), contiguous(drag, dtype=float),
                            None if force is None else contiguous(force, dtype=float), contiguous(gravity, dtype=float),
                            stored, seen, int(interval_index), interval, tolerance, out)
    return out


#: Law codes of ``_native.drag_coefficient``.
LAW_CODES = {"reference": 0, "standard": 1, "di_felice": 2}


def drag_coefficient(u_rel: np.ndarray, law: str, scale: float, diameter: float, c_d_infinity: float,
                     viscosity: float, voidage: np.ndarray | None) -> np.ndarray:
    """beta of each grain of ``u_rel`` (n, 2 or 3) [kg/s] (``drag.drag_coefficient`` for one
    diameter; ``scale`` the law's constant factor, pi/8 rho or pi/8 rho nu)."""
    u_rel = np.ascontiguousarray(u_rel, dtype=float)
    out = np.empty(u_rel.shape[0])
    alpha = None if voidage is None else np.ascontiguousarray(voidage, dtype=float)
    _native.drag_coefficient(u_rel, u_rel.shape[1], LAW_CODES[law], scale, diameter, c_d_infinity, viscosity,
                             alpha, out)
    return out
