"""Which loops the exchange kernels and the statistics run: compiled (``_native``, C) or numpy.

The kernels of ``exchange`` and ``drag`` are written in numpy, and that is their definition.
For the intervals of a few hundred grains that most cases have, numpy's cost per call, not
the arithmetic, sets their time (a microsecond or more for each of the dozens of operations
per kernel); ``_native.c`` holds the same loops compiled, each with the same floating-point
operations in the same order (``_native.c`` says where the C library's log, exp and pow may
differ from numpy's in the last bit). The kernels call them where they apply: the
interpolation and the projection entries on grids of one column (nx = 1, the 1DV fluid), the
stencil's projection and gather, the drag coefficients of one grain diameter, the eddy
fluctuations (``dispersion.EddyDispersion.sample``, after its draws), the non-drag force
estimate (``coupling.coupler.grains.NonDragForces.estimate``), the per-grain loops of the
particle statistics (``coupling.driver.statistics.ParticleStatistics.record``: the profile
bins, the hop tracker and the bed collisions; numpy's results to the bit) and the coupler's
per-grain glue around the engine (``coupling.coupler.coupler.Coupler._read_grains``,
``_write_drag`` and ``_record_exchange`` with the fluid's applied impulse: each one loop of
numpy's operations, in numpy's order, to the bit).

The same switch covers the compiled loops of the 1DV fluid step (``cfd.native``,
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
fluid_native.enabled = enabled  # the 1DV fluid step's loops, by the same choice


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
    _refuse_other_dtypes("non_drag_forces", ("stored", "seen"), [stored, seen], [_FLOAT64, np.dtype(np.int64)])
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


def _refuse_other_dtypes(kernel: str, names: tuple, arrays: list, dtypes: list) -> None:
    """TypeError unless each of ``arrays`` (called ``names``) is C-contiguous of its dtype in
    ``dtypes`` (the compiled loop writes into them)."""
    if [a.dtype for a in arrays] == dtypes and all([a.flags.c_contiguous for a in arrays]):
        return
    for name, a, dtype in zip(names, arrays, dtypes):
        if a.dtype != dtype or not a.flags.c_contiguous:
            raise TypeError(f"{kernel}: {name} must be contiguous {dtype.name}, not {a.dtype}"
                            f"{'' if a.flags.c_contiguous else ' (not contiguous)'}")


_FLOAT64 = np.dtype(np.float64)
_PROFILES = ("count", "sum_u", "sum_v")
_COLLISIONS = ("last_v", "last_u", "max_y", "seen", "last_sample", "last_x", "path_x", "impact_hist", "rebound_hist",
               "stokes_hist")
_COLLISIONS_DTYPES = [_FLOAT64] * 3 + [np.dtype(np.bool_), np.dtype(np.int64)] + [_FLOAT64] * 5


def profiles(y: np.ndarray, u: np.ndarray, v: np.ndarray, y_low: float, inv_bin_width: float, moving_speed: float,
             count: np.ndarray, sum_u: np.ndarray, sum_v: np.ndarray) -> tuple[float, int]:
    """The profile bins of ``statistics.ParticleStatistics.record``: the grains at heights ``y``
    counted into ``count`` and their ``u`` and ``v`` summed into ``sum_u`` and ``sum_v`` (float64,
    in place); returns the sum of the u of the moving grains (speed above ``moving_speed``) and
    their number."""
    _refuse_other_dtypes("profiles", _PROFILES, [count, sum_u, sum_v], [_FLOAT64] * 3)
    contiguous = np.ascontiguousarray
    return _native.profiles(contiguous(y, dtype=float), contiguous(u, dtype=float), contiguous(v, dtype=float),
                            float(y_low), float(inv_bin_width), float(moving_speed), count, sum_u, sum_v)


def collisions(ids: np.ndarray, x: np.ndarray, y: np.ndarray, u: np.ndarray, v: np.ndarray, tracker, sample: int,
               length_x: float, near_bed: float, stokes_per_speed: float, angle_bins_per_degree: float,
               stokes_edges: np.ndarray, impact_hist: np.ndarray, rebound_hist: np.ndarray,
               stokes_hist: np.ndarray) -> tuple:
    """The loop of ``statistics.ParticleStatistics._collisions`` over the grains ``ids`` (unique,
    inside the ``tracker``'s arrays, a ``statistics.HopTracker``), which it updates with the
    histograms (float64, in place). Returns ``(hits, deferred, hop_sum, n_hops, hop_max,
    length_sum, n_lengths)``: ``hits`` (4, n_hits) the last u and v and the u and v of the grains
    that hit the bed; ``deferred`` True when one of their angles or log10 St lies within 1e-9 bins
    of a bin edge, where the C library's atan2 and log10 may choose another bin than numpy's: the
    histograms are then left for the caller to fill with numpy's."""
    t = tracker
    _refuse_other_dtypes("collisions", _COLLISIONS, [t.last_v, t.last_u, t.max_y, t.seen, t.last_sample, t.last_x,
                                                     t.path_x, impact_hist, rebound_hist, stokes_hist],
                         _COLLISIONS_DTYPES)
    contiguous = np.ascontiguousarray
    hits = np.empty((4, ids.size))
    n_hits, deferred, *sums = _native.collisions(
        contiguous(ids, dtype=np.intp), contiguous(x, dtype=float), contiguous(y, dtype=float),
        contiguous(u, dtype=float), contiguous(v, dtype=float), t.last_v, t.last_u, t.max_y, t.seen, t.last_sample,
        t.last_x, t.path_x, int(sample), float(length_x), float(near_bed), float(stokes_per_speed),
        float(angle_bins_per_degree), contiguous(stokes_edges, dtype=float), impact_hist, rebound_hist, stokes_hist,
        hits)
    return (hits[:, :n_hits], bool(deferred), *sums)


def read_grains(types: np.ndarray, position: np.ndarray, velocity: np.ndarray, ids: np.ndarray, mobile_type: int,
                length_x: float, y_origin: float, crest: float | None) -> tuple:
    """The grains of type ``mobile_type`` among the engine's per-atom arrays ``types``, ``ids``
    (int32, nlocal) and ``position``, ``velocity`` (float64, nlocal, 3), of any strides
    (``coupler.Coupler._read_grains`` and its ``_drag_height``; ``crest``: where sheltered grains
    take their drag, None without sheltering). Returns ``(rows, ids, x, y, position, velocity,
    y_drag)``, new arrays, ``y_drag`` the same object as ``y`` when no grain lies below the crest."""
    n = _native.count_type(types, mobile_type)
    rows = np.empty(n, dtype=np.intp)
    grain_ids = np.empty(n, dtype=np.int32)
    grain_position, grain_velocity = np.empty((n, 3)), np.empty((n, 3))
    x, y, y_drag = np.empty(n), np.empty(n), np.empty(n)  # (cheaper than views of the rows of one block)
    below = _native.read_grains(types, mobile_type, position, velocity, ids, length_x, y_origin, crest, rows,
                                grain_ids, grain_position, grain_velocity, x, y, y_drag)
    return rows, grain_ids, x, y, grain_position, grain_velocity, y_drag if below else y


def write_drag(seen: np.ndarray, target: np.ndarray, coefficient: np.ndarray, explicit: np.ndarray, lift: np.ndarray,
               previous: np.ndarray, steps: int, timestep: float, setup: bool, rows: np.ndarray,
               hook: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The drag (n, 3) [N] of ``coupler.Coupler._write_drag`` and the impulse it and the lift give
    over the interval (``grains.interval_impulse``) [N s], written with the lift into the rows
    ``rows`` (intp) of the engine's drag ``hook`` (nlocal, 3); the float64 inputs of any strides."""
    n = rows.size
    force, impulse = np.empty((n, 3)), np.empty((n, 3))
    _native.write_drag(seen, target, coefficient, explicit, lift, previous, steps, timestep, setup, rows, hook,
                       force, impulse)
    return force, impulse


def record_exchange(velocity: np.ndarray, position: np.ndarray, seen: np.ndarray, shelter: np.ndarray,
                    fluctuation: np.ndarray, impulse: np.ndarray) -> tuple[np.ndarray, ...]:
    """The per-grain part of ``coupler.Coupler._record_exchange``: the sample's u, v, w, z,
    fluid_u and fluid_v (n,), new arrays, and the impulse summed over the grains, x and y (2,)
    [N s], as numpy sums ``impulse[:, :2].sum(axis=0)``."""
    n = velocity.shape[0]
    u, v, w, z, fluid_u, fluid_v = np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    impulse_sum = np.empty(2)
    _native.record_exchange(velocity, position, seen, shelter, fluctuation, impulse, u, v, w, z, fluid_u, fluid_v,
                            impulse_sum)
    return u, v, w, z, fluid_u, fluid_v, impulse_sum


def fluid_impulse(applied, cell_volumes: np.ndarray) -> np.ndarray:
    """``applied.impulse(cell_volumes)`` (``cfd.state.AppliedExchange``, (2,) [N s]): compiled
    when its force fields and ``cell_volumes`` are C-contiguous float64 of one shape, numpy's
    otherwise (its order of summation would follow their layout)."""
    out = np.empty(2)
    if _native.fluid_impulse(applied.force_x, applied.force_y, cell_volumes, applied.dt, out):
        return out
    return applied.impulse(cell_volumes)
