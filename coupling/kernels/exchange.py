"""Exchange of fields between the fluid cells and the grains.

Fluid to grains (interpolation, DESIGN §5 step 2)
    Bilinear interpolation from the cell centres (x_i, y_j) of `cfd.grid.Grid`::

        f(x, y) = sum over the 4 surrounding centres of w_x w_y f[j, i],
        w_x = 1 - |x - x_i| / dx,   w_y = 1 - |y - y_j| / (y_{j+1} - y_j),

    periodic in x (the centres x_{nx-1} and x_0 + L_x are neighbours across the
    seam; positions are wrapped with x mod L_x) and clamped in y: below the first
    centre y_1 and above the last one a grain sees the first/last row.

    Rough-wall log law below the first centre (optional, for the mean
    streamwise velocity over a fixed rough bed, DESIGN §3.1)::

        U(y) = U_1 ln(30 y / k_s) / ln(30 y_1 / k_s)   for k_s/30 < y < y_1,
        U(y) = 0                                        for y <= k_s/30,

    with U_1 the value interpolated along x on the first row of centres. It is
    the profile the wall function assumes between the bed and y_1, so a grain
    resting in the bed (y <= k_s/30, the virtual origin of the log law) sees no
    mean flow. Only U is corrected by default; V, k, eps, nu_t and dU/dy keep
    the clamped first-row values.

Sheltering inside the roughness layer (``sheltering_factor``, ``sheltered_drag``)
    Below the crest of the frozen layer a grain sees the fraction s(y) of the fluid
    velocity, the linear roughness-layer profile of ``coupling.config.roughness`` (Nikora
    et al. 2004); its drag beta (s U - t) is split into a part implicit in U and an explicit
    rest, so that the exchange stays exact.

Grains to fluid (projection, DESIGN §5 step 5)
    A per-grain quantity q_p (a drag force, a grain volume, a turbulence source)
    is shared among the cells with weights W_p[j, i] = X_p(i) Y_p(j) that sum to
    one for every grain, so that the sum over cells of the projected field
    equals the sum over grains of q_p to round-off::

        Q[j, i] = sum_p X_p(i) Y_p(j) q_p.

    * X_p: overlap of a top-hat of width w_x = max(dx, d) centred on the grain
      with the periodic cells, divided by w_x. With w_x = dx this is the
      cloud-in-cell kernel, the transpose of the linear interpolation above;
      when grains are larger than cells it smooths over one diameter. The
      weights are differences of the top-hat's cumulative distribution at the
      faces, so they telescope to 1.
    * Y_p: overlap of [y - d/2, y + d/2] with the cells, divided by d, i.e. a
      smoothing over one diameter (the vertical extent of the grain). A fixed
      width keeps the weights continuous in y on stretched grids, where a width
      tied to the local cell height would jump at every face. The part of the
      interval below ``grid.y_bottom`` is folded into the first cell and the
      part above ``grid.depth`` into the last one, so nothing is lost at the bed
      or at the lid. With lo/hi the ends of the interval in cells j_lo <= j_hi::

          Y(j_lo) = (y_{j_lo+1} - lo)/d,   Y(j_hi) = (hi - y_{j_hi})/d,
          Y(j)    = dy_j/d  for j_lo < j < j_hi,

      (when j_lo = j_hi the two end terms and -dy_j/d add up to 1). The middle
      cells are accumulated as a difference array (+1/d at j_lo + 1, -1/d at
      j_hi) summed along y afterwards, so the cost does not grow with d/dy.

    `project_to_cells` returns cell totals; the caller divides by the cell
    volumes ``grid.volumes(W)`` to obtain densities.

Implementation: the interpolation is four gathers of the stacked fields, the
projection one ``np.bincount`` over every (stencil entry, column) pair; there is
no loop over grains and nothing is built per call that grows with the grid. The
1DV interpolation and projection entries and the stencil's projection and gather
run the same operations as compiled loops when they are built
(``coupling.kernels.native``: same results, a few microseconds per call).

References
----------
Hockney, R. W. & Eastwood, J. W. (1988). Computer Simulation Using Particles,
ch. 5 (cloud-in-cell assignment and interpolation). Adam Hilger.

Yeganeh-Bakhtiary, A., Gotoh, H. & Sakai, T. (2000). Applicability of
Euler-Lagrange coupling multiphase-flow model to bed-load transport under high
bottom shear. J. Hydraulic Research 38(5), 389-398 (wall function, log law).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.sparse as sparse

from cfd.grid import Grid

from coupling.config.roughness import roughness_layer_factor
from coupling.kernels import native

# Largest lookup table used to locate grains among the y faces/centres; beyond it
# (extremely stretched grids) the location falls back to a binary search.
_MAX_TABLE = 1 << 16
# Below this many grains the binary search is faster than the table (it is one numpy call
# against a dozen: 4 against 16 us for 100 grains, 31 against 35 us for 1 000; measured).
_MIN_TABLE_QUERIES = 1000


@dataclass(frozen=True)
class _Locator:
    """Fast search of a strictly increasing array: index of the last point <= y.

    A uniform table of bin width h = (smallest gap)/2 gives a first guess that
    is at most one off (also under round-off in the bin number), corrected by one
    comparison down and one up. Faster than np.searchsorted for many unsorted
    queries (2.4 times for 10 000 grains, measured); for fewer than
    ``_MIN_TABLE_QUERIES`` the binary search is faster, and gives the same indices.
    """

    points: np.ndarray
    upper: np.ndarray  # points followed by +inf
    table: np.ndarray | None
    inv_h: float

    @classmethod
    def build(cls, points: np.ndarray) -> "_Locator":
        points = np.asarray(points, dtype=float)
        h = 0.5 * np.min(np.diff(points))
        n_bins = int((points[-1] - points[0]) / h) + 2
        table = None
        if n_bins <= _MAX_TABLE:
            starts = points[0] + h * np.arange(n_bins)
            table = np.searchsorted(points, starts, side="right") - 1
            np.clip(table, 0, points.size - 1, out=table)
        return cls(points=points, upper=np.append(points, np.inf), table=table, inv_h=1.0 / h)

    def last_below(self, y: np.ndarray) -> np.ndarray:
        """Index j of the last point with points[j] <= y; -1 below the first point."""
        if self.table is None or y.size < _MIN_TABLE_QUERIES:
            return np.searchsorted(self.points, y, side="right") - 1
        b = (y - self.points[0]) * self.inv_h
        # clipped to the table (maximum and minimum: np.clip's wrappers cost more than the search)
        np.maximum(b, 0.0, out=b)
        np.minimum(b, self.table.size - 1, out=b)
        j = self.table[b.astype(np.intp)]
        j -= self.points[j] > y
        j += self.upper[j + 1] <= y
        return j


@lru_cache(maxsize=16)
def _locators(grid: Grid) -> tuple[_Locator, _Locator]:
    """Locators of the y faces and y centres of a grid (cached: grids are immutable)."""
    return _Locator.build(grid.y_faces), _Locator.build(grid.y_centres)


@lru_cache(maxsize=16)
def _folded_faces(grid: Grid) -> np.ndarray:
    """The y faces of a grid with the bottom at -inf and the lid at +inf (read-only; cached:
    grids are immutable): the y-weights of a grain's interval against them fold what lies
    below the bottom into the first cell and what lies above the lid into the last one."""
    faces = grid.y_faces.copy()
    faces[0], faces[-1] = -np.inf, np.inf
    faces.setflags(write=False)
    return faces


def _check_diameter(diameter, n: int):
    """The grain diameter [m] as a float (one for every grain) or an array of shape (n,),
    checked > 0."""
    if np.ndim(diameter) == 0:
        d = float(diameter)
        if n and not d > 0.0:
            raise ValueError("diameter must be > 0 m for every grain")
        return d
    d = np.broadcast_to(np.asarray(diameter, dtype=float), (n,))
    if n and not np.all(d > 0.0):
        raise ValueError("diameter must be > 0 m for every grain")
    return d


def _check_positions(x, y) -> tuple[np.ndarray, np.ndarray]:
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.ndim != 1 or x.shape != y.shape:
        raise ValueError(f"x and y must be 1-D arrays of the same length, got {x.shape} and {y.shape}")
    return x, y


def _check_field(grid: Grid, field, name: str = "field") -> np.ndarray:
    field = np.asarray(field, dtype=float)
    if field.shape != (grid.ny, grid.nx):
        raise ValueError(f"{name} must have shape (ny, nx) = {(grid.ny, grid.nx)}, got {field.shape}")
    return field


def _wrap_x(grid: Grid, x: np.ndarray) -> np.ndarray:
    """x - L floor(x/L), in [0, L]; L itself can appear by round-off and is handled by the callers."""
    return x - grid.length_x * np.floor(x * (1.0 / grid.length_x))


@dataclass(frozen=True)
class BilinearWeights:
    """Interpolation stencil of a set of grains, built once and applied to many fields.

    Attributes
    ----------
    index : ndarray of intp, shape (4, n)
        Flattened cell indices ``j * nx + i`` of the four centres around grain p
        (south-west, south-east, north-west, north-east).
    weight : ndarray, shape (4, n)
        Their bilinear weights; they sum to 1 for every grain.
    two_corners : bool
        Only the south-west and north-west entries are non-zero (nx = 1).
    y : ndarray, shape (n,)
        Bed-normal positions of the grains [m] (for the log-law correction).
    """

    index: np.ndarray
    weight: np.ndarray
    y: np.ndarray
    two_corners: bool = False

    def apply(self, field: np.ndarray) -> np.ndarray:
        """Interpolate a cell field (ny, nx), or a stack (ny, nx, m), to the grains.

        Returns a new array of shape (n,) or (n, m).
        """
        field = np.asarray(field, dtype=float)
        if field.ndim == 2:
            return self.apply_columns(field.reshape(1, -1))[0]
        stacked = np.ascontiguousarray(np.moveaxis(field.reshape((-1,) + field.shape[2:]), -1, 0))
        return self.apply_columns(stacked).T

    def apply_columns(self, fields: np.ndarray) -> np.ndarray:
        """Interpolate m flattened cell fields, shape (m, ny * nx), to the grains: (m, n)."""
        corners = (0, 2) if self.two_corners else range(4)
        out = None
        for corner in corners:
            term = np.take(fields, self.index[corner], axis=1)
            term *= self.weight[corner]
            out = term if out is None else out.__iadd__(term)
        return out

    @property
    def matrix(self) -> sparse.csr_array:
        """The stencil as a sparse matrix (n, ny * nx); row p holds grain p's weights."""
        n = self.index.shape[1]
        size = int(self.index.max()) + 1 if n else 0
        return sparse.csr_array((self.weight.T.ravel(), self.index.T.ravel(), np.arange(0, 4 * n + 1, 4)),
                                shape=(n, max(size, 1)))


def bilinear_weights(grid: Grid, x, y) -> BilinearWeights:
    """Bilinear interpolation weights from the cell centres to the grains.

    Parameters
    ----------
    grid : cfd.grid.Grid
        Fluid grid.
    x, y : ndarray, shape (n,)
        Grain centres [m]; x is wrapped periodically, y is clamped to the first
        and last row of centres.

    Returns
    -------
    BilinearWeights
        Stencil to apply to any number of cell fields.
    """
    x, y = _check_positions(x, y)
    n, nx = x.size, grid.nx
    index = np.empty((4, n), dtype=np.intp)
    weight = np.empty((4, n))
    yc = grid.y_centres
    j_south = _locators(grid)[1].last_below(y)
    np.maximum(j_south, 0, out=j_south)  # integers: maximum and minimum are np.clip
    np.minimum(j_south, grid.ny - 2, out=j_south)
    w_north = (y - yc[j_south]) / (yc[j_south + 1] - yc[j_south])
    w_north.clip(0.0, 1.0, out=w_north)
    w_south = 1.0 - w_north
    if nx == 1:
        # every centre of a row is the same cell: the x weights are 1 and 0
        index[0] = index[1] = j_south
        index[2] = index[3] = j_south + 1
        weight[0] = w_south
        weight[2] = w_north
        weight[1] = weight[3] = 0.0
        return BilinearWeights(index=index, weight=weight, y=y, two_corners=True)
    # Position in units of dx from the first centre; its floor is the western centre,
    # -1 meaning the last centre seen across the periodic seam.
    s = _wrap_x(grid, x) * (1.0 / grid.dx) - 0.5
    i_floor = np.floor(s)
    w_east = s - i_floor
    i_west = i_floor.astype(np.intp)
    i_west += nx * (i_west < 0)
    i_east = i_west + 1
    i_east -= nx * (i_east >= nx)
    row_s = j_south * nx
    np.add(row_s, i_west, out=index[0])
    np.add(row_s, i_east, out=index[1])
    np.add(index[0], nx, out=index[2])
    np.add(index[1], nx, out=index[3])
    w_west = 1.0 - w_east
    np.multiply(w_west, w_south, out=weight[0])
    np.multiply(w_east, w_south, out=weight[1])
    np.multiply(w_west, w_north, out=weight[2])
    np.multiply(w_east, w_north, out=weight[3])
    return BilinearWeights(index=index, weight=weight, y=y)


def log_law_factor(grid: Grid, y, roughness: float) -> np.ndarray:
    """Ratio U(y)/U_1 of the rough-wall log law below the first cell centre.

    Parameters
    ----------
    grid : cfd.grid.Grid
        Fluid grid; its first centre y_1 must lie above k_s/30.
    y : ndarray, shape (n,)
        Grain heights above the bed level y = 0 [m].
    roughness : float
        Equivalent roughness k_s [m].

    Returns
    -------
    ndarray, shape (n,)
        ln(30 y/k_s)/ln(30 y_1/k_s) for k_s/30 < y < y_1, 0 for y <= k_s/30,
        1 for y >= y_1.
    """
    y0, inv_y0, inv_log = _log_law_constants(grid, roughness)
    y = np.asarray(y, dtype=float)
    factor = np.log(np.maximum(y, y0) * inv_y0) * inv_log
    return np.minimum(factor, 1.0, out=factor)


@lru_cache(maxsize=16)
def _log_law_constants(grid: Grid, roughness: float) -> tuple[float, float, float]:
    """y_0 = k_s/30, 1/y_0 and 1/ln(y_1/y_0) of `log_law_factor`, checked (cached: grids are
    immutable, and the coupler asks for the same ones every interval; a refusal is not cached)."""
    if not roughness > 0.0:
        raise ValueError(f"roughness k_s = {roughness!r} is not allowed: must be > 0 m")
    y1 = float(grid.y_centres[0])
    y0 = roughness / 30.0
    if not y1 > y0:
        raise ValueError(f"the log law needs the first cell centre y_1 = {y1!r} m above k_s/30 = {y0!r} m")
    return y0, 1.0 / y0, float(1.0 / np.log(y1 / y0))


def interpolate_to_particles(grid: Grid, field, x, y) -> np.ndarray:
    """Interpolate one cell field to the grains (bilinear, periodic in x, clamped in y).

    Parameters
    ----------
    grid : cfd.grid.Grid
        Fluid grid.
    field : ndarray, shape (ny, nx)
        Cell-centred field.
    x, y : ndarray, shape (n,)
        Grain centres [m].

    Returns
    -------
    ndarray, shape (n,)
        Field values at the grains (a new array).
    """
    return bilinear_weights(grid, x, y).apply(_check_field(grid, field))


def interpolate_velocity_log_law(grid: Grid, u, x, y, roughness: float) -> np.ndarray:
    """Interpolate the mean streamwise velocity, with the rough-wall log law below y_1.

    Parameters
    ----------
    grid : cfd.grid.Grid
        Fluid grid.
    u : ndarray, shape (ny, nx)
        Cell-centred mean velocity U [m/s].
    x, y : ndarray, shape (n,)
        Grain centres [m].
    roughness : float
        Equivalent roughness k_s [m] of the fixed bed.

    Returns
    -------
    ndarray, shape (n,)
        U at the grains [m/s]: bilinear above the first centre y_1,
        U_1 ln(30 y/k_s)/ln(30 y_1/k_s) below it, 0 for y <= k_s/30.
    """
    weights = bilinear_weights(grid, x, y)
    return weights.apply(_check_field(grid, u, "u")) * log_law_factor(grid, weights.y, roughness)


def interpolate_fields(grid: Grid, fields: Mapping[str, np.ndarray], x, y,
                       log_law_roughness: float | None = None,
                       log_law_fields: Iterable[str] = ("U",)) -> dict[str, np.ndarray]:
    """Interpolate several cell fields to the grains with one shared stencil.

    Parameters
    ----------
    grid : cfd.grid.Grid
        Fluid grid.
    fields : mapping of str to ndarray, shape (ny, nx)
        Cell fields by name, e.g. ``{"U": U, "V": V, "k": k, "eps": eps,
        "nu_t": nu_t, "dUdy": dUdy}``.
    x, y : ndarray, shape (n,)
        Grain centres [m].
    log_law_roughness : float, optional
        Equivalent roughness k_s [m]. When given, the fields named in
        ``log_law_fields`` follow the rough-wall log law below the first centre
        (see `interpolate_velocity_log_law`).
    log_law_fields : iterable of str
        Names of the fields that get the log-law correction (default ``("U",)``).

    Returns
    -------
    dict of str to ndarray, shape (n,)
        Values at the grains, same keys as ``fields`` (new arrays).
    """
    names, stack = stack_fields(grid, fields)
    return interpolate_stack(grid, names, stack, x, y, log_law_roughness, log_law_fields)


def stack_fields(grid: Grid, fields: Mapping[str, np.ndarray]) -> tuple[list[str], np.ndarray]:
    """Names and stack (m, ny * nx) of cell fields, the form `interpolate_stack` reads."""
    names = list(fields)
    stack = np.empty((len(names), grid.ny * grid.nx))
    for c, name in enumerate(names):
        stack[c] = _check_field(grid, fields[name], name).ravel()
    return names, stack


def interpolate_stack(grid: Grid, names: list[str], stack: np.ndarray, x, y,
                      log_law_roughness: float | None = None,
                      log_law_fields: Iterable[str] = ("U",)) -> dict[str, np.ndarray]:
    """`interpolate_fields` of fields already stacked: ``stack[c]`` is the flattened
    (ny * nx) field ``names[c]`` (built once per flow state by the coupler)."""
    corrected = set(log_law_fields) if log_law_roughness is not None else set()
    unknown = corrected - set(names)
    if unknown:
        raise ValueError(f"log_law_fields {sorted(unknown)} are not among the fields {sorted(names)}")
    if not names:
        return {}
    if native.enabled and grid.nx == 1:  # the same loop compiled (`coupling.kernels.native`)
        x, y = _check_positions(x, y)
        y0, inv_y0, inv_log = _log_law_constants(grid, log_law_roughness) if corrected else (1.0, 1.0, 1.0)
        flags = bytes(name in corrected for name in names)
        values = native.interpolate_rows(grid.y_centres, stack, y, flags, inv_y0, y0, inv_log)
        return dict(zip(names, values))
    weights = bilinear_weights(grid, x, y)
    values = weights.apply_columns(stack)
    if corrected:
        factor = log_law_factor(grid, weights.y, log_law_roughness)
        for c, name in enumerate(names):
            if name in corrected:
                values[c] *= factor
    return dict(zip(names, values))


def _x_stencil(grid: Grid, x: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Periodic top-hat of width max(dx, d): cell indices and weights, shape (K, n)."""
    n, nx, dx = x.size, grid.nx, grid.dx
    if nx == 1:
        return np.zeros((1, n), dtype=np.intp), np.ones((1, n))
    width = np.maximum(d, dx)
    inv_width = 1.0 / width
    lo = _wrap_x(grid, x) - 0.5 * width
    first = np.floor(lo * (1.0 / dx))
    n_cells = int(np.ceil(width.max() / dx)) + 1
    cells = np.empty((n_cells, n), dtype=np.intp)
    weights = np.empty((n_cells, n))
    # Cumulative distribution of the top-hat at the faces of the unwrapped line; it is
    # 0 at the west face of the first cell (up to round-off in `first`) and 1 at the
    # east face of the last one, so the weights telescope to 1.
    f_low = np.zeros(n)
    first_index = first.astype(np.intp)
    for k in range(n_cells):
        f_high = ((first + (k + 1)) * dx - lo) * inv_width
        np.clip(f_high, 0.0, 1.0, out=f_high)
        np.subtract(f_high, f_low, out=weights[k])
        np.remainder(first_index + k, nx, out=cells[k])
        f_low = f_high
    return cells, weights


def project_to_cells(grid: Grid, x, y, values, diameter) -> np.ndarray:
    """Distribute per-grain quantities to the fluid cells, conserving their totals.

    Parameters
    ----------
    grid : cfd.grid.Grid
        Fluid grid.
    x, y : ndarray, shape (n,)
        Grain centres [m]; x may lie outside [0, L_x) (wrapped), y may lie below
        ``grid.y_bottom`` or above ``grid.depth`` (folded into the first or last
        cell).
    values : ndarray, shape (n,) or (n, m)
        Quantities carried by each grain (forces [N], volumes [m^3], ...).
    diameter : float or ndarray, shape (n,)
        Grain diameter d [m]; sets the kernel widths max(dx, d) in x and d in y.

    Returns
    -------
    ndarray, shape (ny, nx) or (ny, nx, m)
        Totals per cell (not densities; divide by ``grid.volumes(W)``), a new
        array. The sum over cells equals the sum over grains to round-off.
    """
    x, y = _check_positions(x, y)
    n = x.size
    values = np.asarray(values, dtype=float)
    if values.ndim not in (1, 2) or values.shape[0] != n:
        raise ValueError(f"values must have shape (n,) or (n, m) with n = {n}, got {values.shape}")
    d = np.broadcast_to(np.asarray(diameter, dtype=float), (n,))
    if n and not np.all(d > 0.0):
        raise ValueError("diameter must be > 0 m for every grain")
    nx, ny = grid.nx, grid.ny
    shape = (ny, nx) + values.shape[1:]
    if n == 0:
        return np.zeros(shape)

    cells_x, weights_x = _x_stencil(grid, x, d)
    n_x = cells_x.shape[0]

    # y: the interval [lo, hi] of length d. Moving a grain that lies wholly below the
    # bottom (above the lid) up (down) to touch it leaves its folded weights unchanged
    # and keeps the end terms below of order d.
    faces = grid.y_faces
    half = 0.5 * d
    y_c = np.clip(y, grid.y_bottom - half, grid.depth + half)
    lo = y_c - half
    hi = y_c + half
    locate_faces = _locators(grid)[0]
    j_lo = locate_faces.last_below(lo)
    np.clip(j_lo, 0, ny - 1, out=j_lo)
    # j_lo <= j_hi since lo <= hi; an end lying on a face may be given to either cell.
    j_hi = locate_faces.last_below(hi)
    np.clip(j_hi, 0, ny - 1, out=j_hi)
    inv_d = 1.0 / d
    end_lo = (faces[j_lo + 1] - lo) * inv_d
    end_hi = (hi - faces[j_hi]) * inv_d

    # Rows [0, ny nx) take the end terms, rows [ny nx, ny nx + (ny + 1) nx) the
    # difference array of the middle cells (+1/d at j_lo + 1, -1/d at j_hi).
    # Each (slot, grain, column) entry is accumulated with one bincount.
    n_end = ny * nx
    n_rows = n_end + (ny + 1) * nx
    columns = values.reshape(n, -1)
    m = columns.shape[1]
    index = np.empty((4, n_x, n), dtype=np.intp)
    weight = np.empty((4, n_x, n))
    row_lo = j_lo * nx
    row_hi = j_hi * nx
    for k in range(n_x):
        np.add(row_lo, cells_x[k], out=index[0, k])
        np.add(row_hi, cells_x[k], out=index[1, k])
        np.multiply(weights_x[k], end_lo, out=weight[0, k])
        np.multiply(weights_x[k], end_hi, out=weight[1, k])
        np.multiply(weights_x[k], inv_d, out=weight[2, k])
    np.add(index[0], n_end + nx, out=index[2])
    np.add(index[1], n_end, out=index[3])
    np.negative(weight[2], out=weight[3])
    flat_index = index.ravel()
    flat_weight = weight.reshape(4 * n_x, n)
    rows = np.empty((n_rows, m))
    for c in range(m):
        rows[:, c] = np.bincount(flat_index, weights=(flat_weight * columns[:, c]).ravel(), minlength=n_rows)
    ends = rows[:n_end].reshape(ny, nx, -1)
    middle = np.cumsum(rows[n_end:].reshape(ny + 1, nx, -1), axis=0)[:ny]
    total = ends + grid.dy[:, None, None] * middle
    return total.reshape(shape)


def _projection_entries(grid: Grid, x, y, diameter) -> tuple[np.ndarray, np.ndarray, int]:
    """The entries of grain i's row of the projection weights: cell indices and weights, shape
    (S, n) (S = y-cells spanned times x-cells; zero weights pad grains spanning fewer cells),
    and the number of x-cells per y-cell of the stencil (see `projection_matrix`)."""
    x, y = _check_positions(x, y)
    n = x.size
    nx, ny = grid.nx, grid.ny
    d = _check_diameter(diameter, n)
    if n == 0:
        return np.zeros((0, 0), dtype=np.intp), np.zeros((0, 0)), 1
    if native.enabled and nx == 1 and np.ndim(d) == 0:  # the same loop compiled (`coupling.kernels.native`)
        faces, folded, capacity = column_stencil_geometry(grid, d)
        jj, w_y = native.stencil_rows(faces, folded, y, d, grid.y_bottom, grid.depth, capacity)
        return jj, w_y, 1
    half = 0.5 * d
    y_c = y.clip(grid.y_bottom - half, grid.depth + half)
    lo, hi = y_c - half, y_c + half
    locate_faces = _locators(grid)[0]
    j_lo = locate_faces.last_below(lo)
    j_hi = locate_faces.last_below(hi)
    for j_end in (j_lo, j_hi):  # clipped to the cells (integers: maximum and minimum are np.clip)
        np.maximum(j_end, 0, out=j_end)
        np.minimum(j_end, ny - 1, out=j_end)
    span = int((j_hi - j_lo).max()) + 1
    faces = _folded_faces(grid)
    # every y-cell offset of the span at once, shape (span, n)
    j = j_lo + np.arange(span)[:, None]
    inside = j <= j_hi
    jj = np.minimum(j, ny - 1)
    w_y = np.where(inside, (np.minimum(hi, faces[jj + 1]) - np.maximum(lo, faces[jj])) / d, 0.0)
    if nx == 1:  # one x-cell of weight 1 (w_y * 1.0 is w_y): the y-cells are the entries
        return jj, w_y, 1
    cells_x, weights_x = _x_stencil(grid, x, np.broadcast_to(d, (n,)))
    n_x = cells_x.shape[0]
    cols = (jj * nx)[:, None, :] + cells_x[None, :, :]
    vals = w_y[:, None, :] * weights_x[None, :, :]
    return cols.reshape(span * n_x, n), vals.reshape(span * n_x, n), n_x


def column_stencil_geometry(grid: Grid, diameter: float) -> tuple[np.ndarray, np.ndarray, int]:
    """What the compiled loop of the projection entries on a grid of one column reads of the
    grid besides ``y_bottom`` and ``depth`` (``native.stencil_rows``, ``native.source_cells``):
    its y faces, the same folded (`_folded_faces`) and the span to allocate first for grains
    of ``diameter`` [m] (cached)."""
    return grid.y_faces, _folded_faces(grid), _span_capacity(grid, diameter)


@lru_cache(maxsize=64)
def _span_capacity(grid: Grid, diameter: float) -> int:
    """The most y-cells an interval of length ``diameter`` can meet on ``grid`` (an interval
    of length d meets at most ceil(d / smallest dy) + 1 cells; cached: grids are immutable)."""
    return min(grid.ny, int(np.ceil(diameter / float(np.min(grid.dy)))) + 1)


def projection_matrix(grid: Grid, x, y, diameter) -> sparse.csr_array:
    """The weights of `project_to_cells` as a sparse matrix W, shape (n, ny nx).

    Row i holds the weights W_p[j, i] of grain i over the cells (flattened, row-major
    (ny, nx)); each row sums to 1 (to round-off). ``W.T @ q`` is the projection of the
    per-grain quantities q (equal to `project_to_cells` to round-off) and ``W @ f`` the
    transposed gather, the mean of the cell field f over each grain's kernel. A drag
    F_i = beta_i ((W U)_i - u_i) then gives, summed over the grains, exactly minus the
    force K (U_p - U) of the projected coefficient K = W^T beta / V_cell on the fluid
    (DESIGN 3, semi-implicit drag). `projection_stencil` applies the same weights without
    building the matrix, to the bit.

    The y-weights are the lengths of [y - d/2, y + d/2] in each cell over d, the part
    below ``grid.y_bottom`` folded into the first cell and the part above ``grid.depth``
    into the last one, as in `project_to_cells`.
    """
    x, _ = _check_positions(x, y)
    n = x.size
    shape = (n, grid.ny * grid.nx)
    if n == 0:
        _projection_entries(grid, x, y, diameter)  # the same checks
        return sparse.csr_array(shape)
    cols, vals, _ = _projection_entries(grid, x, y, diameter)
    rows = np.broadcast_to(np.arange(n), cols.shape)
    matrix = sparse.coo_array((vals.ravel(), (rows.ravel(), cols.ravel())), shape=shape)
    return matrix.tocsr()


@dataclass(frozen=True)
class ProjectionStencil:
    """The weights of `projection_matrix`, applied without building the sparse matrix.

    Every grain has the same number of entries (cell index, weight), in increasing cell
    order along axis 0 (zero weights pad grains that span fewer cells). ``project(q)`` is
    ``W.T @ q`` and ``gather(f)`` is ``W @ f`` to the bit: the same products, added in the
    order of scipy's sparse products (``csc_matvecs``: for every cell, grain by grain;
    ``csr_matvec``: for every grain, cell by cell in increasing order), and an entry of
    weight zero leaves a sum unchanged. Built once per interval and used for the
    projection of the sources and the gather of the new fluid velocity.

    Attributes
    ----------
    index : ndarray of intp, shape (S, n)
        Flattened cell indices ``j * nx + i`` of grain p's entries, increasing along axis 0.
    weight : ndarray, shape (S, n)
        Their weights; they sum to 1 for every grain (to round-off).
    n_cells : int
        ny * nx.
    matrix : scipy.sparse.csr_array or None
        Set instead when the x-stencil wraps onto itself (more x-cells per grain than nx),
        so that a grain would hold one cell twice: then the products are the matrix's.
    """

    index: np.ndarray
    weight: np.ndarray
    n_cells: int
    matrix: sparse.csr_array | None = None

    def project(self, values: np.ndarray) -> np.ndarray:
        """Cell totals of per-grain quantities ``values`` (n, m): W.T @ values, shape (n_cells, m)."""
        values = np.asarray(values, dtype=float)
        if self.matrix is not None:
            return np.asarray(self.matrix.T @ values)
        if native.enabled:  # the same loop compiled (`coupling.kernels.native`)
            return native.project(self.index, self.weight, values, self.n_cells)
        n, m = values.shape
        # one bincount over the entries in the order (column c, grain p, slot s) into the bins
        # cell m + c, the rows of the (n_cells, m) result: for every cell of every column the
        # entries are added grain by grain, as csc_matvecs adds them
        bins = self.index.T.ravel()[None, :] * m + np.arange(m)[:, None]  # (m, n S)
        products = values.T[:, :, None] * self.weight.T[None, :, :]  # (m, n, S): column, grain, slot
        out = np.bincount(bins.ravel(), weights=products.ravel(), minlength=self.n_cells * m)
        return out.reshape(self.n_cells, m)

    def gather(self, fields: np.ndarray) -> np.ndarray:
        """The mean of flattened cell fields ``fields`` (m, n_cells) over each grain's
        kernel: W @ fields[c] for every c, shape (m, n)."""
        fields = np.asarray(fields, dtype=float)
        if self.matrix is not None:
            return np.stack([self.matrix @ f for f in fields])
        if native.enabled:  # the same loop compiled (`coupling.kernels.native`)
            return native.gather(self.index, self.weight, fields)
        terms = np.take(fields, self.index, axis=1)  # (m, S, n): every entry's cell value
        terms *= self.weight
        out = np.zeros((fields.shape[0], self.index.shape[1]))
        for slot in range(self.index.shape[0]):  # added slot by slot, in increasing cell order
            out += terms[:, slot]
        return out


def projection_stencil(grid: Grid, x, y, diameter) -> ProjectionStencil:
    """The projection weights of `projection_matrix` as a `ProjectionStencil`."""
    n_cells = grid.ny * grid.nx
    cols, vals, n_x = _projection_entries(grid, x, y, diameter)
    if n_x > grid.nx:
        return ProjectionStencil(cols, vals, n_cells, matrix=projection_matrix(grid, x, y, diameter))
    if grid.nx > 1 and cols.size:
        # the x-cells of a row wrap at the periodic seam: sort each grain's entries by cell
        # (no cell twice: n_x <= nx; the padding entries of weight zero may repeat one)
        order = np.argsort(cols, axis=0, kind="stable")
        cols = np.take_along_axis(cols, order, axis=0)
        vals = np.take_along_axis(vals, order, axis=0)
    return ProjectionStencil(cols, vals, n_cells)


def sphere_volume_in_cells(grid: Grid, x, y, diameter: float) -> np.ndarray:
    """Volume of spheres that lies inside the fluid domain, per cell [m3], shape (ny, nx).

    For frozen bed grains that the fluid domain reaches into (an erodible bed, whose fluid
    bottom is the frozen crest): each sphere of centre (x, y) and diameter d is cut by
    the y-faces into slices of volume pi [r^2 (z2 - z1) - (z2^3 - z1^3)/3] (z measured from
    the centre, r = d/2); the parts below ``grid.y_bottom`` or above ``grid.depth`` are not
    in the domain and are left out. Along x each slice is shared with the top-hat weights of
    `project_to_cells`.
    """
    x, y = _check_positions(x, y)
    out = np.zeros((grid.ny, grid.nx))
    if x.size == 0:
        return out
    r = 0.5 * float(diameter)
    d = np.full(x.size, float(diameter))
    cells_x, weights_x = _x_stencil(grid, x, d)
    faces = grid.y_faces
    for j in range(grid.ny):
        z1 = np.clip(faces[j] - y, -r, r)
        z2 = np.clip(faces[j + 1] - y, -r, r)
        slice_volume = np.pi * (r * r * (z2 - z1) - (z2**3 - z1**3) / 3.0)
        if not np.any(slice_volume > 0.0):
            continue
        for k in range(cells_x.shape[0]):
            out[j] += np.bincount(cells_x[k], weights=slice_volume * weights_x[k], minlength=grid.nx)
    return out


def sheltering_factor(y, crest: float, trough: float) -> np.ndarray:
    """Fraction of the fluid velocity a grain sees at height ``y`` inside the roughness layer.

    The roughness-layer profile of ``coupling.config.roughness`` (Nikora et al. 2004: linear
    below the crest z_c, zero at the trough z_t)::

        s(y) = (y - z_t)/(z_c - z_t) clipped to [0, 1],

    applied to the velocity (mean and fluctuation) that the fluid model gives at the grain
    centre: the fluid model is spanwise averaged and extrapolates the log law below the crest,
    where the frozen grains around shelter a grain lying among them.

    Parameters
    ----------
    y : ndarray, shape (n,)
        Grain centres [m] (fluid coordinates).
    crest, trough : float
        Crest and trough levels of the frozen layer [m] (fluid coordinates), crest > trough.

    Returns
    -------
    ndarray, shape (n,)
        s in [0, 1]: 1 at and above the crest, 0 at and below the trough (a new array).
    """
    return roughness_layer_factor(y, crest, trough)


def sheltered_drag(coefficient: np.ndarray, target: np.ndarray, shelter: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Split the drag of sheltered grains into its part implicit in the fluid velocity and
    an explicit rest, so that the fluid still receives exactly minus what the grains do.

    A grain that sees the fraction s of the fluid velocity U (s from `sheltering_factor`)
    takes F = beta (s U - t), with beta its drag coefficient [kg/s] and t (n, 3) the velocity
    its drag pulls towards (its velocity minus the sheltered fluctuation, plus the shift of
    the implicit integration) [m/s]. Written as::

        F = (beta s) (U - t) - beta (1 - s) t,

    the first part enters the fluid's implicit operator with the coefficient beta s (K of
    DESIGN 3) and the pull t, the second is an explicit force on the grain (and minus it on
    the fluid). With s = 1 the drag is unchanged (explicit part zero); with s = 0 the grain
    is not pulled by the fluid at all.

    Parameters
    ----------
    coefficient : ndarray, shape (n,)
        beta_i >= 0 [kg/s].
    target : ndarray, shape (n, 3)
        t_i [m/s].
    shelter : ndarray, shape (n,)
        s_i in [0, 1].

    Returns
    -------
    (ndarray (n,), ndarray (n, 3))
        The implicit coefficient beta s [kg/s] and the explicit force -beta (1 - s) t [N]
        (new arrays).
    """
    coefficient = np.asarray(coefficient, dtype=float)
    shelter = np.asarray(shelter, dtype=float)
    # (the least and the largest s: NaN in either fails)
    if shelter.shape != coefficient.shape or (shelter.size and not (shelter.min() >= 0.0 and shelter.max() <= 1.0)):
        raise ValueError(f"shelter must have the shape {coefficient.shape} of the coefficients and lie in [0, 1]")
    explicit = -(coefficient * (1.0 - shelter))[:, None] * np.asarray(target, dtype=float)
    return coefficient * shelter, explicit
