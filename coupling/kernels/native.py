"""Which loops the exchange kernels and the statistics run: compiled (``_native``, C) or numpy.

The kernels of ``exchange`` and ``drag`` are written in numpy, and that is their definition.
For the intervals of a few hundred grains that most cases have, numpy's cost per call, not
the arithmetic, sets their time (a microsecond or more for each of the dozens of operations
per kernel); ``_native.c`` holds the same loops compiled, each with the same floating-point
operations in the same order (``_native.c`` says where the C library's log, exp and pow may
differ from numpy's in the last bit). The kernels call them where they apply: the
interpolation and the projection entries on grids of one column (nx = 1, the 1DV fluid), the
stencil's projection and gather, the drag coefficients of one grain diameter, the eddy
fluctuations (``dispersion.EddyDispersion.sample``, all of it but its draws), the non-drag force
estimate (``coupling.coupler.grains.NonDragForces.estimate``), the per-grain arithmetic of the
coupler's drag (``coupling.coupler.grains.drag_terms``: numpy's bits, given the compiled drag
coefficients), the per-grain loops of the particle statistics
(``coupling.driver.statistics.ParticleStatistics.record``: the profile bins, the hop tracker
and the bed collisions; numpy's results to the bit), on a grid of one column the fluid's
sources of a coupling interval (``coupling.coupler.coupler.Coupler._project_sources``: the
stencils, the per-grain columns and their projection in one call before the sum over the
ranks, the source averages and the block of sources in one after it, ``source_cells`` and
``source_block``; ``_add_turbulence_source`` in one, ``turbulence_source``; numpy's results to
the bit, and the drag law's where the coupler's compiled drag takes it), and two per-cell
loops of the coupler that run once per interval: the sums of the x-momentum budget
(``coupling.coupler.budget.ColumnBudget.accumulate``) and the cell-centred fluid fields
(``coupling.coupler.fields.FluidFieldCache``), each a dozen or two numpy calls on a few dozen
cells (numpy's results to the bit); and the coupler's per-grain glue around the engine
(``coupling.coupler.coupler.Coupler._read_grains``, ``_write_drag`` and ``_record_exchange``
with the fluid's applied impulse: each one loop of numpy's operations, in numpy's order, to
the bit).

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


def expired_eddies(ids: np.ndarray, remaining: np.ndarray, redraw_all: bool):
    """``(expired, position, top)``: the ids (intp, positive) whose eddies expire,
    ``remaining[id] <= 0`` (all with ``redraw_all``), and their positions in ``ids``, ordered by
    id, and the largest id ``top`` (``dispersion.EddyDispersion.sample``); ``expired`` and
    ``position`` are None when ``top`` lies beyond ``remaining`` (grow the per-id arrays and
    ask again)."""
    expired = np.empty(ids.size, dtype=np.intp)
    position = np.empty(ids.size, dtype=np.intp)
    count, top = _native.expired_eddies(ids, remaining, redraw_all, expired, position)
    if count < 0:
        return None, None, top
    return expired[:count], position[:count], top


def fluctuations(ids: np.ndarray, expired: np.ndarray, position: np.ndarray, draws: np.ndarray, k, eps,
                 lifetime_scale: float, r_u: np.ndarray, r_2: np.ndarray, seen: np.ndarray, remaining: np.ndarray,
                 nu_t, dUdy, c_u: float, c_v: float, max_correlation: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(u', v') of the grains ``ids`` (intp, unique, inside the per-id arrays) after the
    ``expired`` grains (at ``position``, from `expired_eddies`) took the ``draws`` (2, m) and
    started their lifetimes, and the lifetimes counted down by ``dt`` in place
    (``dispersion.EddyDispersion.sample``)."""
    _refuse_other_dtypes("fluctuations", ("r_u", "r_2", "seen", "remaining"), [r_u, r_2, seen, remaining],
                         [_FLOAT64, _FLOAT64, np.dtype(np.bool_), _FLOAT64])
    out = np.empty((2, ids.size))
    contiguous = np.ascontiguousarray
    _native.fluctuations(ids, expired, position, contiguous(draws, dtype=float), contiguous(k, dtype=float),
                         contiguous(eps, dtype=float), lifetime_scale, r_u, r_2, seen, remaining,
                         contiguous(nu_t, dtype=float), contiguous(dUdy, dtype=float), c_u, c_v, max_correlation,
                         dt, out)
    return out[0], out[1]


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


#: The voidage buffer of ``_native.drag_terms`` for the laws without one (nothing is written to it).
_NO_VOIDAGE = np.empty(0)


def drag_terms(velocity: np.ndarray, u_f: np.ndarray, v_f: np.ndarray, mean_u: np.ndarray, mean_v: np.ndarray,
               concentration: np.ndarray, law: str, scale: float, diameter: float, c_d_infinity: float,
               viscosity: float, drag_scale: float, min_voidage: float, sheltering: tuple | None,
               implicit: tuple | None) -> tuple:
    """``coupler.grains.drag_terms`` (its parameters; ``scale``: the law's constant factor,
    ``drag.law_scale``; ``min_voidage``: the least voidage of the law ``"di_felice"``): the
    tuple (coefficient, target, u_mean_rel, fluctuation, voidage or None, shelter, explicit).
    The input arrays go to the loop as they are, not copied (one call fewer each per interval):
    it refuses any but C-contiguous float64 of this machine's byte order (TypeError; numpy's
    ValueError for an array that is not contiguous)."""
    n = velocity.shape[0]
    y, crest, trough = (None, 0.0, 0.0) if sheltering is None else sheltering
    if not (sheltering is None or crest > trough):
        raise ValueError(f"the roughness layer needs crest {crest!r} m above trough {trough!r} m")
    mass, other, lift, interval = (None, None, None, 0.0) if implicit is None else implicit
    di_felice = law == "di_felice"
    coefficient, shelter, voidage = np.empty(n), np.empty(n), np.empty(n) if di_felice else None
    target, u_mean_rel, fluctuation, explicit = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 2)), np.empty((n, 3))
    _native.drag_terms(velocity, u_f, v_f, mean_u, mean_v, concentration if di_felice else None, LAW_CODES[law], scale,
                       diameter, c_d_infinity, viscosity, drag_scale, min_voidage, y, crest, trough, mass, other, lift,
                       interval, coefficient, target, u_mean_rel, fluctuation,
                       _NO_VOIDAGE if voidage is None else voidage, shelter, explicit)
    return coefficient, target, u_mean_rel, fluctuation, voidage, shelter, explicit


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


def column_budget(concentration: np.ndarray, U: np.ndarray, U_old: np.ndarray, dy: np.ndarray,
                  force_x: np.ndarray | None, density: float, c_wall: np.ndarray) -> tuple:
    """The sums of one fluid step of ``coupler.budget.ColumnBudget.accumulate`` on cells (ny, nx):
    (int alpha (U - U_old) dy, int alpha dy, the x-mean of alpha_1 c_wall U_1, int f_x/rho dy,
    None without ``force_x``), each as the numpy lines there compute it."""
    contiguous = np.ascontiguousarray
    return _native.column_budget(contiguous(concentration, dtype=float), contiguous(U, dtype=float),
                                 contiguous(U_old, dtype=float), contiguous(dy, dtype=float),
                                 None if force_x is None else contiguous(force_x, dtype=float), float(density),
                                 contiguous(c_wall, dtype=float), U.shape[1])


def fluid_fields(U: np.ndarray, V: np.ndarray, k: np.ndarray, eps: np.ndarray, nu_t: np.ndarray,
                 concentration: np.ndarray, gradient, u_star: np.ndarray | None, wall_scale: float,
                 out: np.ndarray) -> None:
    """The fields of ``coupler.fields.FluidFieldCache._compute`` into ``out`` (7, ny, nx, float64,
    contiguous): U, V at the centres, k, eps, nu_t, dU/dy (``gradient`` a
    ``fields.CentreGradient``; at the first centre |u_star| / wall_scale, the wall function's,
    when ``u_star`` is given) and C."""
    _refuse_other_dtypes("fluid_fields", ("out",), [out], [_FLOAT64])
    contiguous = np.ascontiguousarray
    if gradient.uniform:
        a = b = c = _EMPTY
        twice_spacing = float(gradient.twice_spacing)
    else:
        a, b, c = gradient.coefficients
        twice_spacing = 0.0
    _native.fluid_fields(contiguous(U, dtype=float), contiguous(V, dtype=float), contiguous(k, dtype=float),
                         contiguous(eps, dtype=float), contiguous(nu_t, dtype=float),
                         contiguous(concentration, dtype=float), out, U.shape[1], a, b, c, twice_spacing,
                         float(gradient.first), float(gradient.last),
                         None if u_star is None else contiguous(u_star, dtype=float), float(wall_scale))


_EMPTY = np.empty(0)


#: ``work`` of ``source_cells`` and ``turbulence_source``: the rate of work of the fluctuating
#: drag left out (for later), zero (not fed back) or computed.
WORK_LATER, WORK_ZERO, WORK_COMPUTED = -1, 0, 1


def source_cells(faces: np.ndarray, folded: np.ndarray, y: np.ndarray, y_drag: np.ndarray | None, diameter: float,
                 y_bottom: float, depth: float, capacity: int, coefficient: np.ndarray, target: np.ndarray,
                 previous: np.ndarray, explicit: np.ndarray, u_mean_rel: np.ndarray, fluctuation: np.ndarray,
                 voidage: np.ndarray | None, two_way: bool, setup: bool, work: int, share: float, half_kick: float,
                 grain_volume: float, law: str, scale: float, c_d_infinity: float, viscosity: float,
                 drag_scale: float) -> tuple:
    """``coupler.Coupler._stencils`` and ``_set_fluid_sources`` before the sum over the ranks on
    a grid of one column: the projection entries (index, weight), shape (span, n), of the
    grains at heights ``y`` and of where their drag samples the fluid (``y_drag``; None: at
    ``y``, and the same arrays are returned), and the cell totals (ny, 4 or 5) of the columns
    K, pull_x, kick_x, volume (and the rate of work of the fluctuating drag unless ``work`` is
    ``WORK_LATER``). ``faces``, ``folded``, ``capacity`` as ``stencil_rows`` takes them; the
    per-grain arrays are the coupler's ``_Drag``; ``law``, ``scale``, ``c_d_infinity``,
    ``viscosity`` as ``drag_coefficient`` takes them."""
    contiguous = np.ascontiguousarray
    y = contiguous(y, dtype=float)
    y_drag = None if y_drag is None else contiguous(y_drag, dtype=float)
    n = y.size
    ny = faces.size - 1
    alpha = _work_voidage(law, voidage, work)
    arrays = [contiguous(a, dtype=float) for a in (coefficient, target, previous, explicit, u_mean_rel, fluctuation)]
    cells = np.empty((ny, 4 if work == WORK_LATER else 5))
    while True:
        index = np.empty((capacity, n), dtype=np.intp)
        weight = np.empty((capacity, n))
        drag_index = drag_weight = None
        if y_drag is not None:
            drag_index = np.empty((capacity, n), dtype=np.intp)
            drag_weight = np.empty((capacity, n))
        span, drag_span = _native.source_cells(
            faces, folded, y, y_drag, diameter, y_bottom, depth, index, weight, drag_index, drag_weight, *arrays,
            alpha, int(two_way), int(setup), int(work), share, half_kick, grain_volume, LAW_CODES[law], scale,
            c_d_infinity, viscosity, drag_scale, cells)
        if span >= 0 and drag_span >= 0:
            break
        capacity = -min(span, drag_span)
    index, weight = index[:span], weight[:span]
    if y_drag is None:
        return index, weight, index, weight, cells
    return index, weight, drag_index[:drag_span], drag_weight[:drag_span], cells


def _work_voidage(law: str, voidage: np.ndarray | None, work: int) -> np.ndarray | None:
    """The voidage of the grains as the loops of the rate of work take it: contiguous float64
    for the law ``"di_felice"`` (ValueError when the work is computed without it), None for the
    others."""
    if law == "di_felice" and voidage is None and work == WORK_COMPUTED:
        raise ValueError("drag law 'di_felice' needs the voidage (1 - C) at each grain")
    return None if voidage is None or law != "di_felice" else np.ascontiguousarray(voidage, dtype=float)


def source_block(cells: np.ndarray, two_way: bool, a: float, volume: np.ndarray, work: np.ndarray | None,
                 frozen: np.ndarray, volumes: np.ndarray, minus_volumes: np.ndarray, rho_volumes: np.ndarray,
                 max_solid_fraction: float) -> np.ndarray:
    """``coupler.Coupler._set_fluid_sources`` after the sum over the ranks on a grid of one
    column: the averages ``volume`` and (unless None: left for later) ``work`` (ny, 1) of
    ``SourceAverage`` updated in place with the weight ``a`` from the ``cells`` of
    ``source_cells``, and the source block (7, ny, 1) in the order of ``cfd.state.
    SOURCE_FIELDS`` (two-way) or the solid fraction C (ny, 1) (one-way), a new array."""
    averages = [volume] if work is None else [volume, work]
    _refuse_other_dtypes("source_block", ("volume", "work")[:len(averages)], averages, [_FLOAT64] * len(averages))
    ny = volume.shape[0]
    out = np.empty((7, ny, 1) if two_way else (ny, 1))
    contiguous = np.ascontiguousarray
    _native.source_block(contiguous(cells, dtype=float), int(two_way), a, volume, work, contiguous(frozen, dtype=float),
                         contiguous(volumes, dtype=float), contiguous(minus_volumes, dtype=float),
                         contiguous(rho_volumes, dtype=float), max_solid_fraction, out)
    return out


def turbulence_source(index: np.ndarray, weight: np.ndarray, u_mean_rel: np.ndarray, fluctuation: np.ndarray,
                      voidage: np.ndarray | None, work: int, law: str, scale: float, diameter: float,
                      c_d_infinity: float, viscosity: float, drag_scale: float, a: float, average: np.ndarray,
                      rho_volumes: np.ndarray) -> np.ndarray:
    """``coupler.Coupler._add_turbulence_source`` on a grid of one column: the rate of work of
    the fluctuating drag (``work``: ``WORK_COMPUTED`` or ``WORK_ZERO``) projected with the
    entries ``index``, ``weight``, averaged into ``average`` (ny, 1) in place with the weight
    ``a`` (``SourceAverage.add_work``); returns S_k = average / rho_volumes (ny, 1)."""
    _refuse_other_dtypes("turbulence_source", ("average",), [average], [_FLOAT64])
    alpha = _work_voidage(law, voidage, work)
    contiguous = np.ascontiguousarray
    out = np.empty(average.shape)
    _native.turbulence_source(contiguous(index, dtype=np.intp), contiguous(weight, dtype=float),
                              contiguous(u_mean_rel, dtype=float), contiguous(fluctuation, dtype=float), alpha,
                              int(work), LAW_CODES[law], scale, diameter, c_d_infinity, viscosity, drag_scale, a,
                              average, contiguous(rho_volumes, dtype=float), out)
    return out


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
