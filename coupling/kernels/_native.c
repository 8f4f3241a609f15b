/* Compiled loops of the exchange kernels and the particle statistics, for the few-grain
 * intervals where numpy's per-call cost dominates (coupling/kernels/native.py; README "Speed").
 *
 * Every function here is the loop of one numpy kernel of coupling/kernels/exchange.py,
 * coupling/kernels/drag.py and the others below, with the same floating-point operations in
 * the same order:
 *
 *   interpolate_rows   exchange.interpolate_stack on a grid of one column (nx = 1)
 *   stencil_rows       exchange._projection_entries on a grid of one column (nx = 1)
 *   project            exchange.ProjectionStencil.project
 *   gather             exchange.ProjectionStencil.gather
 *   drag_coefficient   drag.drag_coefficient (laws "reference", "standard", "di_felice")
 *   expired_eddies     dispersion.EddyDispersion.sample before its draws (the grains whose
 *                      eddies expire, in id order)
 *   fluctuations       dispersion.EddyDispersion.sample after its draws (the new draws held,
 *                      the new lifetimes, correlated_fluctuations of the held draws, and the
 *                      lifetimes counted down)
 *   non_drag_forces    coupler.grains.NonDragForces.estimate (the loop of the coupler's
 *                      grain side that the implicit drag needs)
 *   profiles           driver.statistics.ParticleStatistics.record (the profile bins and the
 *                      moving grains' u)
 *   collisions         driver.statistics.ParticleStatistics._collisions (the hop tracker, the
 *                      bed collisions, their histograms and the hop sums)
 *   column_budget      coupler.budget.ColumnBudget.accumulate (the sums of the fluid step's
 *                      terms of the x-momentum budget)
 *   fluid_fields       coupler.fields.FluidFieldCache._compute (the cell-centred fields, their
 *                      centre gradient dU/dy with the wall function's at a rough wall)
 *   drag_terms         coupler.grains.drag_terms, the per-grain arithmetic of Coupler._drag
 *                      (sheltering factor, relative velocities, voidage, drag_coefficient's
 *                      loop, the implicit drag and the sheltered split)
 *   source_cells       coupler.Coupler._stencils and _set_fluid_sources up to the sum over the
 *                      ranks, on a grid of one column (the stencils of the grains and of their
 *                      drag, the per-grain columns K, pull_x, kick_x, volume, work and their
 *                      projection)
 *   source_block       coupler.Coupler._set_fluid_sources after the sum over the ranks (the
 *                      source averages, C and the block of the fluid's sources)
 *   turbulence_source  coupler.Coupler._add_turbulence_source on a grid of one column
 *   count_type, read_grains
 *                      coupler.Coupler._read_grains with _drag_height (the mobile rows of
 *                      the engine's arrays, x modulo the period as numpy's remainder, y above
 *                      the fluid bed, the crest for sheltered grains)
 *   write_drag         coupler.Coupler._write_drag with grains.interval_impulse (the drag,
 *                      the lift, the impulse, written into the engine's drag hook)
 *   record_exchange    the per-grain part of coupler.Coupler._record_exchange (the sample's
 *                      arrays, the impulse summed over the grains as numpy's axis-0
 *                      reduction adds the rows: in turn, not pairwise)
 *   fluid_impulse      cfd.state.AppliedExchange.impulse (C-contiguous fields)
 *
 * The arithmetic (+, -, *, /, sqrt, comparisons) gives the same bits as numpy's when the
 * compiler does not contract a * b + c into one fused operation (built with
 * -ffp-contract=off, setup.py); log, log10, exp and pow are the C library's, which may
 * differ from numpy's own vectorised ones in the last bit, and the drag's |u_r|^2 is summed
 * x, y, z in turn where numpy's einsum sums x + z first, then y (a last-bit difference too;
 * tests/test_kernels_native.py states the bounds). Sums that numpy takes with .sum() are
 * its pairwise sums (numpy_sum), and np.bincount's in grain order. The statistics' atan2
 * and log10 only choose histogram bins; where the C library's and numpy's could choose
 * differently (a value at a bin edge) the bins are left to numpy (collisions: EDGE_MARGIN),
 * so the statistics are numpy's to the bit.
 *
 * Arrays are passed as C-contiguous buffers of float64 (double) or intp (Py_ssize_t),
 * outputs preallocated by the caller; their sizes are checked here, their dtypes by the
 * Python wrappers, which are the only callers (drag_terms checks its inputs' itself: doubles,
 * so that its wrapper passes them on uncopied). The coupler's loops (read_grains and below)
 * read the engine's views and the coupler's per-grain arrays, columns and transposes among
 * them, as they come: of any strides, their dtype and shape checked here (get_array).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

/* numpy's maximum and minimum: NaN propagates */
static inline double np_max(double a, double b) { return (a >= b || a != a) ? a : b; }
static inline double np_min(double a, double b) { return (a <= b || a != a) ? a : b; }

/* index of the last point <= y in a strictly increasing array (np.searchsorted(points, y,
 * side="right") - 1): -1 below the first point; NaN lies beyond the last point */
static Py_ssize_t last_below(const double *points, Py_ssize_t n, double y)
{
    Py_ssize_t lo = 0, hi = n;  /* the answer + 1 lies in [lo, hi] */
    if (y != y)
        return n - 1;
    while (lo < hi) {
        Py_ssize_t mid = lo + (hi - lo) / 2;
        if (points[mid] <= y)
            lo = mid + 1;
        else
            hi = mid;
    }
    return lo - 1;
}

static int check_size(const Py_buffer *b, Py_ssize_t items, Py_ssize_t itemsize, const char *name)
{
    if (b->len != items * itemsize) {
        PyErr_Format(PyExc_ValueError, "%s: %zd bytes, expected %zd", name, b->len, items * itemsize);
        return -1;
    }
    return 0;
}

/* interpolate_rows(y_centres, stack, y, corrected, out, inv_y0, y0, inv_log)
 *
 * stack (m, ny): m cell fields of a one-column grid; y (n,); corrected (m,) bytes, nonzero
 * for the fields that follow the log law below the first centre (factor
 * min(log(max(y, y0) * inv_y0) * inv_log, 1)); out (m, n). */
static PyObject *interpolate_rows(PyObject *self, PyObject *args)
{
    Py_buffer yc, stack, y, corrected, out;
    double inv_y0, y0, inv_log;
    PyObject *result = NULL;
    if (!PyArg_ParseTuple(args, "y*y*y*y*w*ddd", &yc, &stack, &y, &corrected, &out, &inv_y0, &y0, &inv_log))
        return NULL;
    Py_ssize_t ny = yc.len / 8, n = y.len / 8, m = corrected.len;
    if (ny < 2) {
        PyErr_SetString(PyExc_ValueError, "interpolate_rows: fewer than two cell centres");
        goto done;
    }
    if (check_size(&stack, m * ny, 8, "stack") || check_size(&out, m * n, 8, "out"))
        goto done;
    const double *c = yc.buf, *f = stack.buf, *yp = y.buf;
    const unsigned char *log_law = corrected.buf;
    double *o = out.buf;
    int any_log = 0;
    for (Py_ssize_t r = 0; r < m; r++)
        any_log |= log_law[r] != 0;
    for (Py_ssize_t p = 0; p < n; p++) {
        double yy = yp[p];
        Py_ssize_t j = last_below(c, ny, yy);
        if (j < 0)
            j = 0;
        if (j > ny - 2)
            j = ny - 2;
        double w_north = (yy - c[j]) / (c[j + 1] - c[j]);
        w_north = np_min(np_max(w_north, 0.0), 1.0);
        double w_south = 1.0 - w_north;
        double factor = 1.0;
        if (any_log)
            factor = np_min(log(np_max(yy, y0) * inv_y0) * inv_log, 1.0);
        for (Py_ssize_t r = 0; r < m; r++) {
            const double *row = f + r * ny;
            double v = row[j] * w_south;
            v += row[j + 1] * w_north;
            if (log_law[r])
                v *= factor;
            o[r * n + p] = v;
        }
    }
    result = Py_None;
    Py_INCREF(result);
done:
    PyBuffer_Release(&yc);
    PyBuffer_Release(&stack);
    PyBuffer_Release(&y);
    PyBuffer_Release(&corrected);
    PyBuffer_Release(&out);
    return result;
}

/* The entries of stencil_rows (which says what the arguments are) of n grains at heights yp
 * on a one-column grid of ny cells into ix, w (capacity, n), rows [0, span); lo_hi: scratch
 * of 2 n. Returns the span, or -span, writing nothing, when it exceeds the capacity. */
static Py_ssize_t column_stencil(const double *fa, const double *ff, Py_ssize_t ny, const double *yp, Py_ssize_t n,
                                 double d, double y_bottom, double depth, Py_ssize_t *lo_hi, Py_ssize_t capacity,
                                 Py_ssize_t *ix, double *w)
{
    Py_ssize_t nf = ny + 1;
    double half = 0.5 * d, y_min = y_bottom - half, y_max = depth + half;
    Py_ssize_t span = 0;
    for (Py_ssize_t p = 0; p < n; p++) {
        double y_c = np_min(np_max(yp[p], y_min), y_max);
        Py_ssize_t j_lo = last_below(fa, nf, y_c - half), j_hi = last_below(fa, nf, y_c + half);
        j_lo = j_lo < 0 ? 0 : (j_lo > ny - 1 ? ny - 1 : j_lo);
        j_hi = j_hi < 0 ? 0 : (j_hi > ny - 1 ? ny - 1 : j_hi);
        lo_hi[2 * p] = j_lo;
        lo_hi[2 * p + 1] = j_hi;
        if (j_hi - j_lo + 1 > span)
            span = j_hi - j_lo + 1;
    }
    if (span > capacity)
        return -span;
    for (Py_ssize_t p = 0; p < n; p++) {
        double y_c = np_min(np_max(yp[p], y_min), y_max);
        double lo = y_c - half, hi = y_c + half;
        Py_ssize_t j_lo = lo_hi[2 * p], j_hi = lo_hi[2 * p + 1];
        for (Py_ssize_t k = 0; k < span; k++) {
            Py_ssize_t j = j_lo + k, jj = j < ny - 1 ? j : ny - 1;
            ix[k * n + p] = jj;
            w[k * n + p] = j <= j_hi ? (np_min(hi, ff[jj + 1]) - np_max(lo, ff[jj])) / d : 0.0;
        }
    }
    return span;
}

/* stencil_rows(faces, folded, y, d, y_bottom, depth, index, weight) -> span
 *
 * The projection entries of grains at heights y (n,) of diameter d on a one-column grid of
 * y faces ``faces`` (ny + 1,) (``folded``: the same with -inf and +inf at the ends): the
 * y-cells j_lo + k, k < span, of each grain's interval [y_c - d/2, y_c + d/2] and its
 * length in each over d, into index and weight (capacity, n) rows [0, span). Returns
 * -span, writing nothing, when span exceeds the capacity (the caller grows the arrays). */
static PyObject *stencil_rows(PyObject *self, PyObject *args)
{
    Py_buffer faces, folded, y, index, weight;
    double d, y_bottom, depth;
    PyObject *result = NULL;
    Py_ssize_t *lo_hi = NULL;
    if (!PyArg_ParseTuple(args, "y*y*y*dddw*w*", &faces, &folded, &y, &d, &y_bottom, &depth, &index, &weight))
        return NULL;
    Py_ssize_t nf = faces.len / 8, ny = nf - 1, n = y.len / 8;
    Py_ssize_t capacity = n ? weight.len / 8 / n : 0;
    if (ny < 1) {
        PyErr_SetString(PyExc_ValueError, "stencil_rows: no cell (fewer than two faces)");
        goto done;
    }
    if (check_size(&folded, nf, 8, "folded") || check_size(&index, capacity * n, sizeof(Py_ssize_t), "index")
            || check_size(&weight, capacity * n, 8, "weight"))
        goto done;
    lo_hi = PyMem_Malloc(2 * (size_t)(n ? n : 1) * sizeof(Py_ssize_t));
    if (lo_hi == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    result = PyLong_FromSsize_t(column_stencil(faces.buf, folded.buf, ny, y.buf, n, d, y_bottom, depth, lo_hi,
                                               capacity, index.buf, weight.buf));
done:
    PyMem_Free(lo_hi);
    PyBuffer_Release(&faces);
    PyBuffer_Release(&folded);
    PyBuffer_Release(&y);
    PyBuffer_Release(&index);
    PyBuffer_Release(&weight);
    return result;
}

/* column c of out (n_cells, m) += W.T @ column c of values (n, m), W given by its entries
 * ix, w (slots, n): the sum over the grains in increasing order, slot by slot within a grain */
static void project_column(const Py_ssize_t *ix, const double *w, Py_ssize_t slots, Py_ssize_t n, const double *v,
                           Py_ssize_t m, Py_ssize_t c, double *o)
{
    for (Py_ssize_t p = 0; p < n; p++) {
        double value = v[p * m + c];
        for (Py_ssize_t s = 0; s < slots; s++)
            o[ix[s * n + p] * m + c] += value * w[s * n + p];
    }
}

/* project(index, weight, values, out): out (n_cells, m) = W.T @ values (n, m), W given by
 * its entries index, weight (S, n); each sum over the grains in increasing order, slot by
 * slot within a grain (the order of the bincount of ProjectionStencil.project). */
static PyObject *project(PyObject *self, PyObject *args)
{
    Py_buffer index, weight, values, out;
    Py_ssize_t n, m, n_cells;
    PyObject *result = NULL;
    if (!PyArg_ParseTuple(args, "y*y*y*w*nnn", &index, &weight, &values, &out, &n, &m, &n_cells))
        return NULL;
    Py_ssize_t slots = n ? weight.len / 8 / n : 0;
    if (check_size(&index, slots * n, sizeof(Py_ssize_t), "index") || check_size(&weight, slots * n, 8, "weight")
            || check_size(&values, n * m, 8, "values") || check_size(&out, n_cells * m, 8, "out"))
        goto done;
    const Py_ssize_t *ix = index.buf;
    const double *w = weight.buf, *v = values.buf;
    double *o = out.buf;
    for (Py_ssize_t q = 0; q < slots * n; q++) {
        if (ix[q] < 0 || ix[q] >= n_cells) {
            PyErr_SetString(PyExc_IndexError, "project: a cell index lies outside the cells");
            goto done;
        }
    }
    memset(o, 0, (size_t)(n_cells * m) * sizeof(double));
    for (Py_ssize_t c = 0; c < m; c++)
        project_column(ix, w, slots, n, v, m, c, o);
    result = Py_None;
    Py_INCREF(result);
done:
    PyBuffer_Release(&index);
    PyBuffer_Release(&weight);
    PyBuffer_Release(&values);
    PyBuffer_Release(&out);
    return result;
}

/* gather(index, weight, fields, out): out (m, n) = W @ fields[c] for the m flattened cell
 * fields (m, n_cells), added slot by slot from zero (ProjectionStencil.gather). */
static PyObject *gather(PyObject *self, PyObject *args)
{
    Py_buffer index, weight, fields, out;
    Py_ssize_t n, m;
    PyObject *result = NULL;
    if (!PyArg_ParseTuple(args, "y*y*y*w*nn", &index, &weight, &fields, &out, &n, &m))
        return NULL;
    Py_ssize_t slots = n ? weight.len / 8 / n : 0, n_cells = m ? fields.len / 8 / m : 0;
    if (check_size(&index, slots * n, sizeof(Py_ssize_t), "index") || check_size(&weight, slots * n, 8, "weight")
            || check_size(&fields, m * n_cells, 8, "fields") || check_size(&out, m * n, 8, "out"))
        goto done;
    const Py_ssize_t *ix = index.buf;
    const double *w = weight.buf, *f = fields.buf;
    double *o = out.buf;
    for (Py_ssize_t q = 0; m > 0 && q < slots * n; q++) {  /* no field: nothing is read */
        if (ix[q] < 0 || ix[q] >= n_cells) {
            PyErr_SetString(PyExc_IndexError, "gather: a cell index lies outside the cells");
            goto done;
        }
    }
    for (Py_ssize_t c = 0; c < m; c++) {
        const double *field = f + c * n_cells;
        for (Py_ssize_t p = 0; p < n; p++) {
            double sum = 0.0;
            for (Py_ssize_t s = 0; s < slots; s++)
                sum += field[ix[s * n + p]] * w[s * n + p];
            o[c * n + p] = sum;
        }
    }
    result = Py_None;
    Py_INCREF(result);
done:
    PyBuffer_Release(&index);
    PyBuffer_Release(&weight);
    PyBuffer_Release(&fields);
    PyBuffer_Release(&out);
    return result;
}

/* C_D Re_p of the standard drag curve, Clift, Grace & Weber (1978) Table 5.2 (as
 * drag.standard_drag_times_reynolds: the range of Re_p picks the formula; inf and NaN keep
 * the first one's value) */
static double standard_times_reynolds(double re)
{
    if (re < 0.01)
        return 24.0 + 0.1875 * re;
    double w = log10(re);
    if (re < 20.0)
        return 24.0 * (1.0 + 0.1315 * pow(re, 0.82 - 0.05 * w));
    if (re < 260.0)
        return 24.0 * (1.0 + 0.1935 * pow(re, 0.6305));
    double s = 0.0;
    if (re < 1500.0) {
        s += 1.6435 * 1.0;
        s += -1.1242 * w;
        s += 0.1558 * (w * w);
    } else if (re < 1.2e4) {
        s += -2.4571 * 1.0;
        s += 2.5558 * w;
        s += -0.9295 * (w * w);
        s += 0.1049 * pow(w, 3.0);
    } else if (re < 4.4e4) {
        s += -1.9181 * 1.0;
        s += 0.6370 * w;
        s += -0.0636 * (w * w);
    } else if (re < INFINITY) {
        s += -4.3390 * 1.0;
        s += 1.5809 * w;
        s += -0.1546 * (w * w);
    } else {
        return 24.0 + 0.1875 * re;
    }
    return re * pow(10.0, s);
}

/* beta = |F_D| / |u_r| of n grains [kg/s] for u (n, components) into out (the loop of
 * drag_coefficient, which says what the arguments are); -1 with a ValueError when a voidage
 * (law 2) lies outside (0, 1] */
static int drag_betas(const double *ur, Py_ssize_t n, Py_ssize_t components, int law, double scale, double d,
                      double cdinf, double nu, const double *a, double *o)
{
    double scale_d = scale * d, cdinf_d = cdinf * d, stokes = 24.0 * nu;
    for (Py_ssize_t p = 0; p < n; p++) {
        const double *r = ur + p * components;
        double sq = r[0] * r[0];
        for (Py_ssize_t k = 1; k < components; k++)
            sq += r[k] * r[k];
        double speed = sqrt(sq);
        if (law == 0) {
            o[p] = scale_d * (cdinf_d * speed + stokes);
        } else if (law == 1) {
            o[p] = scale_d * standard_times_reynolds(speed * d / nu);
        } else {
            double ap = a[p];
            if (!(ap > 0.0) || ap > 1.0) {
                PyErr_SetString(PyExc_ValueError, "voidage must lie in (0, 1] at every grain");
                return -1;
            }
            double re_s = ap * speed * d / nu;
            double t = 1.5 - log10(re_s);
            double chi = 3.7 - 0.65 * exp(-0.5 * (t * t));
            o[p] = scale_d * pow(ap, 1.0 - chi) * (0.3969 * re_s + 6.048 * sqrt(re_s) + 23.04);
        }
    }
    return 0;
}

/* drag_coefficient(u_rel, components, law, scale, d, cdinf, viscosity, voidage, out)
 *
 * beta = |F_D| / |u_r| of each grain [kg/s] for u_rel (n, components); law 0 "reference"
 * (scale = pi/8 rho), 1 "standard" (scale = pi/8 rho nu), 2 "di_felice" (scale = pi/8 rho
 * nu, voidage (n,) in (0, 1], else None). */
static PyObject *drag_coefficient(PyObject *self, PyObject *args)
{
    Py_buffer u, out, alpha = {0};
    Py_ssize_t components;
    int law;
    double scale, d, cdinf, nu;
    PyObject *voidage;
    PyObject *result = NULL;
    if (!PyArg_ParseTuple(args, "y*niddddOw*", &u, &components, &law, &scale, &d, &cdinf, &nu, &voidage, &out))
        return NULL;
    Py_ssize_t n = out.len / 8;
    if (law < 0 || law > 2) {
        PyErr_Format(PyExc_ValueError, "drag_coefficient: unknown law code %d (0, 1 or 2)", law);
        goto done;
    }
    if (check_size(&u, n * components, 8, "u_rel"))
        goto done;
    if (law == 2) {
        if (PyObject_GetBuffer(voidage, &alpha, PyBUF_SIMPLE) < 0)
            goto done;
        if (check_size(&alpha, n, 8, "voidage"))
            goto done;
    }
    if (drag_betas(u.buf, n, components, law, scale, d, cdinf, nu, alpha.buf, out.buf) < 0)
        goto done;
    result = Py_None;
    Py_INCREF(result);
done:
    PyBuffer_Release(&u);
    PyBuffer_Release(&out);
    if (alpha.obj != NULL)
        PyBuffer_Release(&alpha);
    return result;
}

/* expired_eddies(ids, remaining, redraw_all, expired, position)
 *
 * The grains of dispersion.EddyDispersion.sample whose eddies expire: the positions p of the
 * ids (intp, n) with remaining[id] <= 0 (every position with redraw_all), as
 * np.flatnonzero(remaining[ids] <= 0.0), into position, and their ids into expired, both
 * ordered by increasing id (np.argsort(expired, kind="stable") when they are not: the ids
 * are unique, so any sort gives the same order). Returns (count, max_id): count is -1, and
 * nothing is written, when max_id lies beyond remaining (the caller grows its per-id arrays
 * and asks again). ValueError for an id below 1 ("atom ids must be positive", checked
 * first, as numpy's ids.min() < 1) and for an id that expires twice ("ids must be unique"). */
typedef struct { Py_ssize_t id, position; } expiry;

static int by_id(const void *a, const void *b)
{
    Py_ssize_t x = ((const expiry *)a)->id, y = ((const expiry *)b)->id;
    return (x > y) - (x < y);
}

static PyObject *expired_eddies(PyObject *self, PyObject *args)
{
    Py_buffer ids, remaining, expired, position;
    int redraw_all;
    PyObject *result = NULL;
    expiry *pairs = NULL;
    if (!PyArg_ParseTuple(args, "y*y*pw*w*", &ids, &remaining, &redraw_all, &expired, &position))
        return NULL;
    Py_ssize_t n = ids.len / (Py_ssize_t)sizeof(Py_ssize_t), size = remaining.len / 8;
    if (check_size(&ids, n, sizeof(Py_ssize_t), "ids") || check_size(&expired, n, sizeof(Py_ssize_t), "expired")
            || check_size(&position, n, sizeof(Py_ssize_t), "position"))
        goto done;
    const Py_ssize_t *id = ids.buf;
    const double *left = remaining.buf;
    Py_ssize_t *out_id = expired.buf, *out_position = position.buf;
    Py_ssize_t top = 0, m = 0;
    for (Py_ssize_t p = 0; p < n; p++) {
        if (id[p] < 1) {
            PyErr_SetString(PyExc_ValueError, "atom ids must be positive");
            goto done;
        }
        if (id[p] > top)
            top = id[p];
    }
    if (top >= size) {
        result = Py_BuildValue("nn", (Py_ssize_t)-1, top);
        goto done;
    }
    int sorted = 1;
    for (Py_ssize_t p = 0; p < n; p++) {
        if (redraw_all || left[id[p]] <= 0.0) {
            if (m && id[p] < out_id[m - 1])
                sorted = 0;
            out_id[m] = id[p];
            out_position[m] = p;
            m++;
        }
    }
    if (!sorted) {
        pairs = PyMem_Malloc((size_t)m * sizeof(expiry));
        if (pairs == NULL) {
            PyErr_NoMemory();
            goto done;
        }
        for (Py_ssize_t j = 0; j < m; j++) {
            pairs[j].id = out_id[j];
            pairs[j].position = out_position[j];
        }
        qsort(pairs, (size_t)m, sizeof(expiry), by_id);
        for (Py_ssize_t j = 0; j < m; j++) {
            out_id[j] = pairs[j].id;
            out_position[j] = pairs[j].position;
        }
    }
    for (Py_ssize_t j = 1; j < m; j++) {
        if (out_id[j] == out_id[j - 1]) {
            PyErr_SetString(PyExc_ValueError, "ids must be unique");
            goto done;
        }
    }
    result = Py_BuildValue("nn", m, top);
done:
    PyMem_Free(pairs);
    PyBuffer_Release(&ids);
    PyBuffer_Release(&remaining);
    PyBuffer_Release(&expired);
    PyBuffer_Release(&position);
    return result;
}

/* fluctuations(ids, expired, position, draws, k, eps, lifetime_scale, r_u, r_2, seen,
 *              remaining, nu_t, dudy, c_u, c_v, max_correlation, dt, out)
 *
 * dispersion.EddyDispersion.sample after expired_eddies and its draws: the m expired grains
 * (ids expired, at positions position, both intp (m,)) take the draws (2, m) as their held
 * numbers r_u and r_2, are marked seen (bool bytes), and start the eddy lifetime
 * eddy_lifetime(k[position], eps[position]) = (lifetime_scale * k) / eps where eps > 0,
 * else 0; then (correlated_fluctuations of the held draws of every grain)
 *     sigma_u = c_u sqrt(max(k, 0)), sigma_v = c_v sqrt(max(k, 0)),
 *     gamma = clip(nu_t dU/dy / (sigma_u sigma_v), 0, max_correlation) (0 where the product
 *             is not positive), r_v = sqrt(1 - gamma^2) r_2 - gamma r_u,
 *     u' = sigma_u r_u, v' = sigma_v r_v  into out (2, n),
 * and the lifetimes of the grains ids (intp, n, unique) are counted down by dt. */
static PyObject *fluctuations(PyObject *self, PyObject *args)
{
    Py_buffer ids, expired, position, draws, k, eps, r_u, r_2, seen, remaining, nu_t, dudy, out;
    double lifetime_scale, c_u, c_v, max_correlation, dt;
    PyObject *result = NULL;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*dw*w*w*w*y*y*ddddw*", &ids, &expired, &position, &draws, &k, &eps,
                          &lifetime_scale, &r_u, &r_2, &seen, &remaining, &nu_t, &dudy, &c_u, &c_v,
                          &max_correlation, &dt, &out))
        return NULL;
    Py_ssize_t n = ids.len / (Py_ssize_t)sizeof(Py_ssize_t), size = r_u.len / 8;
    Py_ssize_t m = expired.len / (Py_ssize_t)sizeof(Py_ssize_t);
    if (check_size(&ids, n, sizeof(Py_ssize_t), "ids") || check_size(&expired, m, sizeof(Py_ssize_t), "expired")
            || check_size(&position, m, sizeof(Py_ssize_t), "position") || check_size(&draws, 2 * m, 8, "draws")
            || check_size(&r_2, size, 8, "r_2") || check_size(&seen, size, 1, "seen")
            || check_size(&remaining, size, 8, "remaining") || check_size(&k, n, 8, "k")
            || check_size(&eps, n, 8, "eps") || check_size(&nu_t, n, 8, "nu_t") || check_size(&dudy, n, 8, "dUdy")
            || check_size(&out, 2 * n, 8, "out"))
        goto done;
    const Py_ssize_t *id = ids.buf, *gone = expired.buf, *at = position.buf;
    const double *drawn = draws.buf, *kk = k.buf, *ee = eps.buf, *nu = nu_t.buf, *s = dudy.buf;
    double *ru = r_u.buf, *r2 = r_2.buf, *left = remaining.buf, *uo = out.buf, *vo = uo + n;
    char *marked = seen.buf;
    for (Py_ssize_t p = 0; p < n; p++) {
        if (id[p] < 0 || id[p] >= size) {
            PyErr_SetString(PyExc_IndexError, "fluctuations: an id lies outside the per-id arrays");
            goto done;
        }
    }
    for (Py_ssize_t j = 0; j < m; j++) {
        if (gone[j] < 0 || gone[j] >= size || at[j] < 0 || at[j] >= n) {
            PyErr_SetString(PyExc_IndexError, "fluctuations: an expired grain lies outside the arrays");
            goto done;
        }
    }
    for (Py_ssize_t j = 0; j < m; j++) {
        Py_ssize_t g = gone[j], p = at[j];
        ru[g] = drawn[j];
        r2[g] = drawn[m + j];
        marked[g] = 1;
        double scaled = lifetime_scale * kk[p];
        left[g] = ee[p] > 0.0 ? scaled / ee[p] : 0.0;
    }
    for (Py_ssize_t p = 0; p < n; p++) {
        double root_k = sqrt(np_max(kk[p], 0.0));
        double sigma_u = c_u * root_k, sigma_v = c_v * root_k;
        double product = sigma_u * sigma_v, stress = nu[p] * s[p];
        double gamma = product > 0.0 ? stress / product : 0.0;
        gamma = np_min(np_max(gamma, 0.0), max_correlation);
        double a = ru[id[p]], b = r2[id[p]];
        double r_v = sqrt(1.0 - gamma * gamma) * b - gamma * a;
        uo[p] = sigma_u * a;
        vo[p] = sigma_v * r_v;
    }
    for (Py_ssize_t p = 0; p < n; p++)
        left[id[p]] -= dt;
    result = Py_None;
    Py_INCREF(result);
done:
    PyBuffer_Release(&ids);
    PyBuffer_Release(&expired);
    PyBuffer_Release(&position);
    PyBuffer_Release(&draws);
    PyBuffer_Release(&k);
    PyBuffer_Release(&eps);
    PyBuffer_Release(&r_u);
    PyBuffer_Release(&r_2);
    PyBuffer_Release(&seen);
    PyBuffer_Release(&remaining);
    PyBuffer_Release(&nu_t);
    PyBuffer_Release(&dudy);
    PyBuffer_Release(&out);
    return result;
}

/* non_drag_forces(ids, velocity, mass, drag, force, gravity, stored, seen, interval_index,
 *                 interval, tolerance, out)
 *
 * coupler.grains.NonDragForces.estimate after its arrays have grown: the mean non-drag force
 * of the last interval m (v - stored[id]) / dt - drag, or the weight m g for a grain not seen in
 * interval interval_index - 1 or (force given, not None) free of contacts (|force - drag - m g|
 * summed over x, y, z at most tolerance times |drag| + |m g| so summed), into out (n, 3); then
 * stored[id] = v and seen[id] = interval_index. ids: intp, unique, inside stored and seen. */
static PyObject *non_drag_forces(PyObject *self, PyObject *args)
{
    Py_buffer ids, velocity, mass, drag, force = {0}, gravity, stored, seen, out;
    PyObject *force_object;
    long long interval_index;
    double interval, tolerance;
    PyObject *result = NULL;
    if (!PyArg_ParseTuple(args, "y*y*y*y*Oy*w*w*Lddw*", &ids, &velocity, &mass, &drag, &force_object, &gravity,
                          &stored, &seen, &interval_index, &interval, &tolerance, &out))
        return NULL;
    Py_ssize_t n = ids.len / (Py_ssize_t)sizeof(Py_ssize_t), size = seen.len / 8;
    if (force_object != Py_None) {
        if (PyObject_GetBuffer(force_object, &force, PyBUF_SIMPLE) < 0)
            goto done;
        if (check_size(&force, 3 * n, 8, "force"))
            goto done;
    }
    if (check_size(&velocity, 3 * n, 8, "velocity") || check_size(&mass, n, 8, "mass")
            || check_size(&drag, 3 * n, 8, "drag") || check_size(&gravity, 3, 8, "gravity")
            || check_size(&stored, 3 * size, 8, "stored") || check_size(&out, 3 * n, 8, "out"))
        goto done;
    const Py_ssize_t *id = ids.buf;
    for (Py_ssize_t p = 0; p < n; p++) {
        if (id[p] < 0 || id[p] >= size) {
            PyErr_SetString(PyExc_IndexError, "non_drag_forces: an id lies outside the per-id arrays");
            goto done;
        }
    }
    const double *vel = velocity.buf, *m = mass.buf, *dr = drag.buf, *f = force.buf, *g = gravity.buf;
    double *st = stored.buf, *o = out.buf;
    long long *sn = seen.buf;
    double inv_interval = 1.0 / interval;
    for (Py_ssize_t p = 0; p < n; p++) {
        const double *v = vel + 3 * p, *d = dr + 3 * p;
        double *before = st + 3 * id[p], *other = o + 3 * p;
        double m_over_dt = m[p] * inv_interval, weight[3];
        int by_weight = sn[id[p]] != interval_index - 1;
        for (int c = 0; c < 3; c++) {
            other[c] = (v[c] - before[c]) * m_over_dt;
            other[c] -= d[c];
            weight[c] = m[p] * g[c];
        }
        if (f != NULL) {
            const double *fp = f + 3 * p;
            double rest = 0.0, scale_drag = 0.0, scale_weight = 0.0;
            for (int c = 0; c < 3; c++) {
                rest += fabs(fp[c] - d[c] - weight[c]);
                scale_drag += fabs(d[c]);
                scale_weight += fabs(weight[c]);
            }
            by_weight |= rest <= tolerance * (scale_drag + scale_weight);
        }
        if (by_weight)
            for (int c = 0; c < 3; c++)
                other[c] = weight[c];
        for (int c = 0; c < 3; c++)
            before[c] = v[c];
        sn[id[p]] = interval_index;
    }
    result = Py_None;
    Py_INCREF(result);
done:
    PyBuffer_Release(&ids);
    PyBuffer_Release(&velocity);
    PyBuffer_Release(&mass);
    PyBuffer_Release(&drag);
    if (force.obj != NULL)
        PyBuffer_Release(&force);
    PyBuffer_Release(&gravity);
    PyBuffer_Release(&stored);
    PyBuffer_Release(&seen);
    PyBuffer_Release(&out);
    return result;
}

/* numpy's sum of n float64 values: add.reduce starts from the identity 0.0 and adds the
 * pairwise sum of all n (numpy/_core/src/umath/loops_utils.h.src, pairwise_sum: below 8
 * values in turn; up to 128 in eight interleaved partial sums, added pairwise, then the rest
 * in turn; beyond, the two halves, split at a multiple of 8) */
static double pairwise_sum(const double *a, Py_ssize_t n)
{
    if (n < 8) {
        double res = 0.0;
        for (Py_ssize_t i = 0; i < n; i++)
            res += a[i];
        return res;
    }
    if (n <= 128) {
        double r[8], res;
        Py_ssize_t i;
        for (int j = 0; j < 8; j++)
            r[j] = a[j];
        for (i = 8; i < n - (n % 8); i += 8)
            for (int j = 0; j < 8; j++)
                r[j] += a[i + j];
        res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for (; i < n; i++)
            res += a[i];
        return res;
    }
    Py_ssize_t n2 = n / 2;
    n2 -= n2 % 8;
    return pairwise_sum(a, n2) + pairwise_sum(a + n2, n - n2);
}

static double numpy_sum(const double *a, Py_ssize_t n)
{
    return 0.0 + pairwise_sum(a, n);
}

/* profiles(y, u, v, y_low, inv_bin_width, moving_speed, count, sum_u, sum_v)
 *     -> (u_moving_sum, n_moving)
 *
 * The loop of statistics.ParticleStatistics.record over one sample of n grains: the grains
 * in the profile bins floor((y - y_low) inv_bin_width) in [0, nb) counted into count (nb,)
 * and their u and v summed into sum_u and sum_v, each bin's sum of the sample added from
 * 0.0 in grain order (np.bincount), then to the bin; and the sum (numpy's, pairwise) and the
 * number of the u of the grains with u^2 + v^2 > moving_speed^2. */
static PyObject *profiles(PyObject *self, PyObject *args)
{
    Py_buffer y, u, v, count, sum_u, sum_v;
    double y_low, inv_width, moving_speed;
    PyObject *result = NULL;
    double *scratch = NULL;
    if (!PyArg_ParseTuple(args, "y*y*y*dddw*w*w*", &y, &u, &v, &y_low, &inv_width, &moving_speed, &count, &sum_u,
                          &sum_v))
        return NULL;
    Py_ssize_t n = y.len / 8, nb = count.len / 8;
    if (check_size(&u, n, 8, "u") || check_size(&v, n, 8, "v") || check_size(&sum_u, nb, 8, "sum_u")
            || check_size(&sum_v, nb, 8, "sum_v"))
        goto done;
    /* the moving grains' u (n), then per bin the sample's sums of u and v and its count (nb each) */
    scratch = PyMem_Calloc((size_t)(n + 3 * nb) + 1, sizeof(double));
    if (scratch == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    double *moving = scratch, *bin_u = scratch + n, *bin_v = bin_u + nb, *bin_n = bin_v + nb;
    const double *yp = y.buf, *up = u.buf, *vp = v.buf;
    double *c = count.buf, *su = sum_u.buf, *sv = sum_v.buf;
    double threshold = moving_speed * moving_speed;
    Py_ssize_t n_moving = 0;
    for (Py_ssize_t p = 0; p < n; p++) {
        double uu = up[p], vv = vp[p];
        if (uu * uu + vv * vv > threshold)
            moving[n_moving++] = uu;
        double which = floor((yp[p] - y_low) * inv_width);
        if (which >= 0.0 && which < (double)nb) {
            Py_ssize_t w = (Py_ssize_t)which;
            bin_n[w] += 1.0;  /* an integer count: exact */
            bin_u[w] += uu;
            bin_v[w] += vv;
        }
    }
    for (Py_ssize_t b = 0; b < nb; b++) {
        c[b] += bin_n[b];
        su[b] += bin_u[b];
        sv[b] += bin_v[b];
    }
    result = Py_BuildValue("dn", numpy_sum(moving, n_moving), n_moving);
done:
    PyMem_Free(scratch);
    PyBuffer_Release(&y);
    PyBuffer_Release(&u);
    PyBuffer_Release(&v);
    PyBuffer_Release(&count);
    PyBuffer_Release(&sum_u);
    PyBuffer_Release(&sum_v);
    return result;
}

/* How close (in bins) an angle or a log10 St of a bed collision may come to an inner edge of
 * its histogram before the bin is left to numpy: the C library's atan2 and log10 and
 * numpy's own (vectorised, AVX512_SKX here) ones differ by 2 ulp at most, 7e-15 bins of the
 * angles (2 degrees wide, up to 90) and 4e-14 bins of log10 St (0.02 decades, within
 * [-2, 5]) in 200 000 values of each (numpy 2.4, 2026-12-21); the margin is 20 000 times
 * that (a collision lands within it about once in 1e8: its three values, 2e-9 each) */
#define EDGE_MARGIN 1e-9

/* collisions(ids, x, y, u, v, last_v, last_u, max_y, seen, last_sample, last_x, path_x,
 *            sample, length_x, near_bed, stokes_per_speed, angle_bins_per_degree,
 *            stokes_edges, impact_hist, rebound_hist, stokes_hist, hits)
 *     -> (n_hits, deferred, hop_sum, n_hops, hop_max, length_sum, n_lengths)
 *
 * The loop of statistics.ParticleStatistics._collisions over one sample of n grains (ids:
 * intp, unique, inside the per-id tracker arrays last_v, last_u, max_y, last_x, path_x
 * (float64), seen (bool), last_sample (int64), which it updates). A grain is seen when it was
 * in the previous sample; a seen grain near the bed whose v turned from negative to positive
 * hit the bed: its (last u, last v, u, v) go into hits (4, n) columns [0, n_hits) in grain
 * order, its impact and rebound angles (degrees(atan2(-v_in, |u_in|)), degrees(atan2(v, |u|)),
 * in bins of 1 / angle_bins_per_degree, 90 in the last) and log10 St (clipped to the edges)
 * into the three histograms; its hop height (if finite and positive) and hop length (if
 * finite) are summed (numpy's pairwise sum, grain order). When an angle or log10 St lies
 * within EDGE_MARGIN of an inner bin edge, no histogram is touched (deferred = 1): the caller
 * bins the hits with numpy. Duplicate ids are refused (ValueError, the tracker unchanged):
 * numpy's fancy assignment would keep the last one's row, this loop would chain them. */
static PyObject *collisions(PyObject *self, PyObject *args)
{
    Py_buffer ids, x, y, u, v, last_v, last_u, max_y, seen, last_sample, last_x, path_x, edges, impact, rebound,
        stokes, hits;
    long long sample;
    double length_x, near_bed, stokes_per_speed, per_degree;
    PyObject *result = NULL;
    char *scratch = NULL;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*w*w*w*w*w*w*w*Lddddy*w*w*w*w*", &ids, &x, &y, &u, &v, &last_v, &last_u,
                          &max_y, &seen, &last_sample, &last_x, &path_x, &sample, &length_x, &near_bed,
                          &stokes_per_speed, &per_degree, &edges, &impact, &rebound, &stokes, &hits))
        return NULL;
    Py_ssize_t n = ids.len / (Py_ssize_t)sizeof(Py_ssize_t), size = last_v.len / 8;
    Py_ssize_t n_angle = impact.len / 8, n_stokes = stokes.len / 8;
    if (check_size(&ids, n, sizeof(Py_ssize_t), "ids") || check_size(&x, n, 8, "x") || check_size(&y, n, 8, "y")
            || check_size(&u, n, 8, "u") || check_size(&v, n, 8, "v") || check_size(&last_u, size, 8, "last_u")
            || check_size(&max_y, size, 8, "max_y") || check_size(&seen, size, 1, "seen")
            || check_size(&last_sample, size, 8, "last_sample") || check_size(&last_x, size, 8, "last_x")
            || check_size(&path_x, size, 8, "path_x") || check_size(&rebound, n_angle, 8, "rebound_hist")
            || check_size(&edges, n_stokes + 1, 8, "stokes_edges") || check_size(&hits, 4 * n, 8, "hits"))
        goto done;
    if (n_angle < 1 || n_stokes < 1) {
        PyErr_SetString(PyExc_ValueError, "collisions: a histogram of no bins");
        goto done;
    }
    const Py_ssize_t *id = ids.buf;
    for (Py_ssize_t p = 0; p < n; p++) {
        if (id[p] < 0 || id[p] >= size) {
            PyErr_SetString(PyExc_IndexError, "collisions: an id lies outside the tracker arrays");
            goto done;
        }
    }
    /* per grain: its last sample before this one, its hop height and length, its three bins */
    scratch = PyMem_Malloc((size_t)n * (sizeof(long long) + 2 * sizeof(double) + 3 * sizeof(Py_ssize_t)) + 1);
    if (scratch == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    long long *before = (long long *)scratch, *ls = last_sample.buf;
    double *hops = (double *)(before + n), *lengths = hops + n;
    Py_ssize_t *bins = (Py_ssize_t *)(lengths + n);
    /* the ids' last samples, each set to this one: a duplicate finds it set (all are undone) */
    for (Py_ssize_t p = 0; p < n; p++) {
        if (ls[id[p]] == sample) {
            for (Py_ssize_t q = 0; q < p; q++)
                ls[id[q]] = before[q];
            PyErr_SetString(PyExc_ValueError, "collisions: an id appears twice in the sample");
            goto done;
        }
        before[p] = ls[id[p]];
        ls[id[p]] = sample;
    }
    const double *xp = x.buf, *yp = y.buf, *up = u.buf, *vp = v.buf;
    double *lv = last_v.buf, *lu = last_u.buf, *my = max_y.buf, *lx = last_x.buf, *path = path_x.buf;
    unsigned char *sn = seen.buf;
    double *u_in = hits.buf, *v_in = u_in + n, *u_out = v_in + n, *v_out = u_out + n;
    Py_ssize_t n_hits = 0, n_hops = 0, n_lengths = 0;
    double hop_max = 0.0;
    for (Py_ssize_t p = 0; p < n; p++) {
        Py_ssize_t i = id[p];
        double yy = yp[p], vv = vp[p], top = my[i], walked = path[i];
        int was = sn[i] && before[p] == sample - 1;
        if (!was) {  /* new here (or back after a gap): its hop is unknown */
            top = -INFINITY;
            walked = NAN;
        } else {  /* the streamwise step since the last sample, the periodic jump of x undone */
            double step = xp[p] - lx[i];
            step -= length_x * rint(step / length_x);
            walked += step;
        }
        if (was && lv[i] < 0.0 && vv > 0.0 && yy < near_bed) {
            u_in[n_hits] = lu[i];
            v_in[n_hits] = lv[i];
            u_out[n_hits] = up[p];
            v_out[n_hits] = vv;
            n_hits++;
            double hop = top - yy;
            if (isfinite(hop) && hop > 0.0) {
                hop_max = n_hops ? (hop > hop_max ? hop : hop_max) : hop;
                hops[n_hops++] = hop;
            }
            if (isfinite(walked))
                lengths[n_lengths++] = walked;
            top = yy;
            walked = 0.0;
        }
        my[i] = np_max(top, yy);
        path[i] = walked;
        lv[i] = vv;
        lu[i] = up[p];
        lx[i] = xp[p];
        sn[i] = 1;
    }
    int deferred = 0;
    const double *e = edges.buf;
    for (Py_ssize_t k = 0; k < n_hits; k++) {
        double angles[2] = {atan2(-v_in[k], fabs(u_in[k])) * (180.0 / Py_MATH_PI),
                            atan2(v_out[k], fabs(u_out[k])) * (180.0 / Py_MATH_PI)};
        for (int a = 0; a < 2; a++) {
            double t = angles[a] * per_degree, edge = nearbyint(t);
            if (!(t >= 0.0)) {  /* numpy's bincount refuses it too */
                PyErr_SetString(PyExc_ValueError, "collisions: the angle of a bed collision is not a number");
                goto done;
            }
            Py_ssize_t b = (Py_ssize_t)t;
            bins[3 * k + a] = b < n_angle - 1 ? b : n_angle - 1;
            if (edge >= 1.0 && edge <= (double)(n_angle - 1) && fabs(t - edge) <= EDGE_MARGIN)
                deferred = 1;
        }
        double st = log10(np_max(stokes_per_speed * -v_in[k], 1e-300));
        st = np_min(np_max(st, e[0]), e[n_stokes]);
        Py_ssize_t b = last_below(e, n_stokes + 1, st);
        b = b < n_stokes - 1 ? b : n_stokes - 1;
        bins[3 * k + 2] = b;
        double width = e[b + 1] - e[b];
        if ((b > 0 && st - e[b] <= EDGE_MARGIN * width) || (b < n_stokes - 1 && e[b + 1] - st <= EDGE_MARGIN * width))
            deferred = 1;
    }
    if (!deferred) {
        double *ih = impact.buf, *rh = rebound.buf, *sh = stokes.buf;
        for (Py_ssize_t k = 0; k < n_hits; k++) {  /* integer counts: exact */
            ih[bins[3 * k]] += 1.0;
            rh[bins[3 * k + 1]] += 1.0;
            sh[bins[3 * k + 2]] += 1.0;
        }
    }
    result = Py_BuildValue("nidnddn", n_hits, deferred, numpy_sum(hops, n_hops), n_hops, hop_max,
                           numpy_sum(lengths, n_lengths), n_lengths);
done:
    PyMem_Free(scratch);
    PyBuffer_Release(&ids);
    PyBuffer_Release(&x);
    PyBuffer_Release(&y);
    PyBuffer_Release(&u);
    PyBuffer_Release(&v);
    PyBuffer_Release(&last_v);
    PyBuffer_Release(&last_u);
    PyBuffer_Release(&max_y);
    PyBuffer_Release(&seen);
    PyBuffer_Release(&last_sample);
    PyBuffer_Release(&last_x);
    PyBuffer_Release(&path_x);
    PyBuffer_Release(&edges);
    PyBuffer_Release(&impact);
    PyBuffer_Release(&rebound);
    PyBuffer_Release(&stokes);
    PyBuffer_Release(&hits);
    return result;
}

/* numpy's np.add.reduce(cells, axis=1) / nx of one row of nx values (a row's reduction is
 * numpy's sum of its values, numpy_sum, as .sum() of a vector) */
static double x_mean(const double *row, Py_ssize_t nx)
{
    return numpy_sum(row, nx) / (double)nx;
}

/* column_budget(C, U, U_old, dy, force_x, density, c_wall, nx)
 *     -> (start, body, wall, particles)
 *
 * The numpy lines of budget.ColumnBudget.accumulate on cells (ny, nx) (C, U, U_old and
 * force_x, None in one-way runs; dy (ny,), c_wall (nx,)), _x_mean(a) = np.add.reduce(a,
 * axis=1) / nx:
 *     fraction = 1.0 - C;  fraction_u = fraction if nx == 1 else to_x_faces(fraction)
 *         (0.5 * (fraction + fraction[:, i - 1]), periodic)
 *     start = (_x_mean(fraction_u * (U - U_old)) * dy).sum()
 *     body = (_x_mean(fraction) * dy).sum()
 *     wall = np.add.reduce(fraction_u[0] * c_wall * U[0]) / nx
 *     particles = (_x_mean(force_x / density) * dy).sum()  (None without force_x) */
static PyObject *column_budget(PyObject *self, PyObject *args)
{
    Py_buffer conc, u, u_old, dy, cw, fx = {0};
    PyObject *force_obj, *result = NULL;
    double density;
    Py_ssize_t nx;
    if (!PyArg_ParseTuple(args, "y*y*y*y*Ody*n", &conc, &u, &u_old, &dy, &force_obj, &density, &cw, &nx))
        return NULL;
    int two_way = force_obj != Py_None;
    double *work = NULL;
    if (two_way && PyObject_GetBuffer(force_obj, &fx, PyBUF_SIMPLE) < 0)
        goto done;
    Py_ssize_t ny = dy.len / 8;
    if (nx < 1 || ny < 1) {
        PyErr_SetString(PyExc_ValueError, "column_budget: no cells");
        goto done;
    }
    if (check_size(&conc, ny * nx, 8, "C") || check_size(&u, ny * nx, 8, "U") || check_size(&u_old, ny * nx, 8, "U_old")
        || check_size(&cw, nx, 8, "c_wall") || (two_way && check_size(&fx, ny * nx, 8, "force_x")))
        goto done;
    /* rows of nx: fraction, fraction_u, the product to average; columns of ny: the three means times dy */
    work = PyMem_Malloc(sizeof(double) * (3 * nx + 3 * ny));
    if (work == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    double *f = work, *fu = work + nx, *p = work + 2 * nx;
    double *start_col = work + 3 * nx, *body_col = start_col + ny, *part_col = body_col + ny;
    const double *C = conc.buf, *U = u.buf, *U0 = u_old.buf, *h = dy.buf, *c_wall = cw.buf, *F = fx.buf;
    double wall = 0.0;
    for (Py_ssize_t j = 0; j < ny; j++) {
        const Py_ssize_t o = j * nx;
        for (Py_ssize_t i = 0; i < nx; i++)
            f[i] = 1.0 - C[o + i];
        if (nx == 1)
            fu[0] = f[0];
        else
            for (Py_ssize_t i = 0; i < nx; i++)
                fu[i] = 0.5 * (f[i] + f[i == 0 ? nx - 1 : i - 1]);
        for (Py_ssize_t i = 0; i < nx; i++)
            p[i] = fu[i] * (U[o + i] - U0[o + i]);
        start_col[j] = x_mean(p, nx) * h[j];
        body_col[j] = x_mean(f, nx) * h[j];
        if (j == 0) {
            for (Py_ssize_t i = 0; i < nx; i++)
                p[i] = fu[i] * c_wall[i] * U[i];
            wall = numpy_sum(p, nx) / (double)nx;
        }
        if (two_way) {
            for (Py_ssize_t i = 0; i < nx; i++)
                p[i] = F[o + i] / density;
            part_col[j] = x_mean(p, nx) * h[j];
        }
    }
    if (two_way)
        result = Py_BuildValue("dddd", numpy_sum(start_col, ny), numpy_sum(body_col, ny), wall,
                               numpy_sum(part_col, ny));
    else
        result = Py_BuildValue("dddO", numpy_sum(start_col, ny), numpy_sum(body_col, ny), wall, Py_None);
done:
    PyMem_Free(work);
    PyBuffer_Release(&conc);
    PyBuffer_Release(&u);
    PyBuffer_Release(&u_old);
    PyBuffer_Release(&dy);
    PyBuffer_Release(&cw);
    if (two_way && fx.obj != NULL)
        PyBuffer_Release(&fx);
    return result;
}

/* fluid_fields(U, V, k, eps, nu_t, C, out, nx, a, b, c, twice_spacing, first, last, u_star, wall_scale)
 *
 * The fields of coupler.fields.FluidFieldCache._compute into out (7, ny, nx), in the order of
 * FIELD_NAMES, from the state's U (ny, nx), V (ny + 1, nx), k, eps, nu_t and C (ny, nx):
 *     U_c = U if nx == 1 else 0.5 * (U + U[:, i + 1])  (periodic; cell_velocity)
 *     V_c = (V[1:] + V[:-1]) * 0.5  (the same bits as cell_velocity's 0.5 * (...))
 *     k, eps, nu_t, C copied
 *     dUdy = CentreGradient(U_c): inside, (U_c[2:] - U_c[:-2]) / twice_spacing on a uniform
 *         grid (a empty), else a U_c[:-2] + b U_c[1:-1] + c U_c[2:] (a, b, c (ny - 2,));
 *         (U_c[1] - U_c[0]) / first and (U_c[-1] - U_c[-2]) / last at the ends
 *     dUdy[0] = |u_star| / wall_scale on a rough wall (u_star (nx,), else None;
 *         wall_velocity_gradient, wall_scale = kappa y_1) */
static PyObject *fluid_fields(PyObject *self, PyObject *args)
{
    Py_buffer u, v, k, eps, nu_t, conc, out, ca, cb, cc, us = {0};
    PyObject *u_star_obj, *result = NULL;
    Py_ssize_t nx;
    double twice_spacing, first, last, wall_scale;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*w*ny*y*y*dddOd", &u, &v, &k, &eps, &nu_t, &conc, &out, &nx, &ca, &cb,
                          &cc, &twice_spacing, &first, &last, &u_star_obj, &wall_scale))
        return NULL;
    int rough = u_star_obj != Py_None;
    if (rough && PyObject_GetBuffer(u_star_obj, &us, PyBUF_SIMPLE) < 0)
        goto done;
    Py_ssize_t cells = u.len / 8, ny = nx > 0 ? cells / nx : 0;
    int uniform = ca.len == 0;
    if (nx < 1 || ny < 2 || ny * nx != cells) {
        PyErr_SetString(PyExc_ValueError, "fluid_fields: fewer than two cells along y");
        goto done;
    }
    if (check_size(&v, (ny + 1) * nx, 8, "V") || check_size(&k, cells, 8, "k") || check_size(&eps, cells, 8, "eps")
        || check_size(&nu_t, cells, 8, "nu_t") || check_size(&conc, cells, 8, "C")
        || check_size(&out, 7 * cells, 8, "out")
        || (!uniform && (check_size(&ca, ny - 2, 8, "a") || check_size(&cb, ny - 2, 8, "b")
                         || check_size(&cc, ny - 2, 8, "c")))
        || (rough && check_size(&us, nx, 8, "u_star")))
        goto done;
    const double *U = u.buf, *V = v.buf, *A = ca.buf, *B = cb.buf, *Cc = cc.buf;
    double *o = out.buf;
    double *Uc = o, *Vc = o + cells, *dUdy = o + 5 * cells;
    if (nx == 1)
        memcpy(Uc, U, sizeof(double) * cells);
    else
        for (Py_ssize_t j = 0; j < ny; j++)
            for (Py_ssize_t i = 0; i < nx; i++)
                Uc[j * nx + i] = 0.5 * (U[j * nx + i] + U[j * nx + (i + 1 == nx ? 0 : i + 1)]);
    for (Py_ssize_t q = 0; q < cells; q++)
        Vc[q] = (V[q + nx] + V[q]) * 0.5;
    memcpy(o + 2 * cells, k.buf, sizeof(double) * cells);
    memcpy(o + 3 * cells, eps.buf, sizeof(double) * cells);
    memcpy(o + 4 * cells, nu_t.buf, sizeof(double) * cells);
    memcpy(o + 6 * cells, conc.buf, sizeof(double) * cells);
    for (Py_ssize_t j = 1; j < ny - 1; j++)
        for (Py_ssize_t i = 0; i < nx; i++) {
            const double *f = Uc + j * nx + i;
            if (uniform)
                dUdy[j * nx + i] = (f[nx] - f[-nx]) / twice_spacing;
            else
                dUdy[j * nx + i] = A[j - 1] * f[-nx] + B[j - 1] * f[0] + Cc[j - 1] * f[nx];
        }
    for (Py_ssize_t i = 0; i < nx; i++) {
        dUdy[i] = (Uc[nx + i] - Uc[i]) / first;
        dUdy[(ny - 1) * nx + i] = (Uc[(ny - 1) * nx + i] - Uc[(ny - 2) * nx + i]) / last;
    }
    if (rough) {
        const double *s = us.buf;
        for (Py_ssize_t i = 0; i < nx; i++)
            dUdy[i] = fabs(s[i]) / wall_scale;
    }
    result = Py_None;
    Py_INCREF(result);
done:
    PyBuffer_Release(&u);
    PyBuffer_Release(&v);
    PyBuffer_Release(&k);
    PyBuffer_Release(&eps);
    PyBuffer_Release(&nu_t);
    PyBuffer_Release(&conc);
    PyBuffer_Release(&out);
    PyBuffer_Release(&ca);
    PyBuffer_Release(&cb);
    PyBuffer_Release(&cc);
    if (rough && us.obj != NULL)
        PyBuffer_Release(&us);
    return result;
}

/* whether a buffer format is float64 in this machine's byte order: "d", or with its order
 * said ("=d", "@d", and "<d" on little-endian machines: the engine's arrays, ctypes') */
static int native_double(const char *format)
{
    if (format == NULL)
        return 0;
    if (format[0] == '=' || format[0] == '@' || format[0] == (PY_LITTLE_ENDIAN ? '<' : '>'))
        format++;
    return strcmp(format, "d") == 0;
}

/* "O&" converters of drag_terms' inputs: the buffer of a C-contiguous float64 array of this
 * machine's byte order (native_double), or, for optional_doubles, of None (obj and buf NULL);
 * TypeError for another dtype, ValueError (numpy's) for an array that is not C-contiguous.
 * Its caller releases it. */
static int doubles_or_none(PyObject *o, Py_buffer *b, int optional)
{
    if (o == NULL) {  /* the clean-up call after a later argument failed */
        PyBuffer_Release(b);
        return 1;
    }
    if (o == Py_None && optional) {
        memset(b, 0, sizeof(*b));
        return Py_CLEANUP_SUPPORTED;
    }
    if (PyObject_GetBuffer(o, b, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        return 0;
    if (b->itemsize != 8 || !native_double(b->format)) {
        PyErr_Format(PyExc_TypeError, "drag_terms: an input of format %s, not float64 in this machine's byte order",
                     b->format == NULL ? "?" : b->format);
        PyBuffer_Release(b);
        return 0;
    }
    return Py_CLEANUP_SUPPORTED;
}

static int doubles(PyObject *o, void *b) { return doubles_or_none(o, b, 0); }
static int optional_doubles(PyObject *o, void *b) { return doubles_or_none(o, b, 1); }

/* drag_terms(velocity, u_f, v_f, mean_u, mean_v, concentration, law, scale, d, cdinf, viscosity,
 *            drag_scale, min_voidage, y, crest, trough, mass, other, lift, interval,
 *            coefficient, target, u_mean_rel, fluctuation, voidage, shelter, explicit)
 *
 * coupler.grains._drag_terms (the per-grain arithmetic of Coupler._drag) for n grains, in one
 * loop but for the drag coefficients (drag_betas, the loop of drag_coefficient, over u_r):
 *
 *   s = ((y - trough) * (1 / (crest - trough))).clip(0, 1)       sheltering_factor (y given; else 1)
 *   fluctuation = (u_f s, v_f s); mean = (mean_u s, mean_v s)     (u_f, v_f and mean_u, mean_v unsheltered)
 *   u_mean_rel = (mean_u - u_p, mean_v - v_p, -w_p); u_r = u_mean_rel + (fluctuation, 0)
 *   voidage = (1 - C).clip(min_voidage, 1)                        (law 2 "di_felice" only)
 *   beta = drag_coefficient(u_r, ...) [* drag_scale when it is not 1]
 *   target = (u_p - fluctuation, w_p)
 *   beta = beta / (1 + interval beta / m); target += (other + (0, lift, 0)) (interval / m)
 *                                                                 implicit_in_grain_velocity (mass given)
 *   explicit = -(beta (1 - s)) target; coefficient = beta s       sheltered_drag (y given; s in [0, 1]
 *                                                                 else ValueError, NaN included)
 *   coefficient = beta, shelter = 1, explicit = 0                 (no y)
 *
 * numpy's clip keeps x at a bound (-0.0 stays -0.0 at the bound 0) and NaN: np_min(np_max(x,
 * lo), hi). Inputs (n,) or (n, 3), C-contiguous float64, taken as they are (doubles: no copy by
 * the wrapper); concentration (law 2), y and mass (with other and lift) may be None; voidage
 * (n,) for law 2, else anything (not written). */
static PyObject *drag_terms(PyObject *self, PyObject *args)
{
    Py_buffer velocity, u_f, v_f, mean_u, mean_v, concentration, y, mass, other, lift, coefficient, target,
        u_mean_rel, fluctuation, voidage, shelter, explicit;
    int law;
    double scale, d, cdinf, nu, drag_scale, min_voidage, crest, trough, interval;
    PyObject *result = NULL;
    double *u_rel = NULL;
    if (!PyArg_ParseTuple(args, "O&O&O&O&O&O&iddddddO&ddO&O&O&dw*w*w*w*w*w*w*", doubles, &velocity, doubles, &u_f,
                          doubles, &v_f, doubles, &mean_u, doubles, &mean_v, optional_doubles, &concentration, &law,
                          &scale, &d, &cdinf, &nu, &drag_scale, &min_voidage, optional_doubles, &y, &crest, &trough,
                          optional_doubles, &mass, optional_doubles, &other, optional_doubles, &lift, &interval,
                          &coefficient, &target, &u_mean_rel, &fluctuation, &voidage, &shelter, &explicit))
        return NULL;
    Py_ssize_t n = velocity.len / 24;
    int sheltered = y.obj != NULL, implicit = mass.obj != NULL;  /* None: obj NULL */
    if (law < 0 || law > 2) {
        PyErr_Format(PyExc_ValueError, "drag_terms: unknown law code %d (0, 1 or 2)", law);
        goto done;
    }
    if (check_size(&velocity, 3 * n, 8, "velocity") || check_size(&u_f, n, 8, "u_f") || check_size(&v_f, n, 8, "v_f")
            || check_size(&mean_u, n, 8, "mean_u") || check_size(&mean_v, n, 8, "mean_v")
            || check_size(&coefficient, n, 8, "coefficient") || check_size(&target, 3 * n, 8, "target")
            || check_size(&u_mean_rel, 3 * n, 8, "u_mean_rel") || check_size(&fluctuation, 2 * n, 8, "fluctuation")
            || check_size(&shelter, n, 8, "shelter") || check_size(&explicit, 3 * n, 8, "explicit"))
        goto done;
    if (law == 2 && (concentration.obj == NULL || check_size(&concentration, n, 8, "concentration")
                     || check_size(&voidage, n, 8, "voidage"))) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_ValueError, "drag_terms: the law \"di_felice\" needs the concentration");
        goto done;
    }
    if (sheltered && check_size(&y, n, 8, "y"))
        goto done;
    if (implicit && (other.obj == NULL || lift.obj == NULL || check_size(&mass, n, 8, "mass")
                     || check_size(&other, 3 * n, 8, "other") || check_size(&lift, n, 8, "lift"))) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_ValueError, "drag_terms: the implicit drag needs the non-drag force and the lift");
        goto done;
    }
    u_rel = PyMem_Malloc(3 * (size_t)n * sizeof(double) + 1);
    if (u_rel == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    const double *vp = velocity.buf, *uf = u_f.buf, *vf = v_f.buf, *mu = mean_u.buf, *mv = mean_v.buf,
        *c = concentration.buf, *yp = y.buf, *m = mass.buf, *g = other.buf, *l = lift.buf;
    double *beta = coefficient.buf, *t = target.buf, *umr = u_mean_rel.buf, *fl = fluctuation.buf,
        *alpha = voidage.buf, *s = shelter.buf, *e = explicit.buf;
    double inv_thickness = sheltered ? 1.0 / (crest - trough) : 0.0;
    for (Py_ssize_t p = 0; p < n; p++) {
        const double *v = vp + 3 * p;
        double *rel = umr + 3 * p, *r = u_rel + 3 * p, *f = fl + 2 * p;
        double mean_x = mu[p], mean_y = mv[p];
        if (sheltered) {
            double sp = np_min(np_max((yp[p] - trough) * inv_thickness, 0.0), 1.0);
            s[p] = sp;
            f[0] = uf[p] * sp;
            f[1] = vf[p] * sp;
            mean_x *= sp;
            mean_y *= sp;
        } else {
            s[p] = 1.0;
            f[0] = uf[p];
            f[1] = vf[p];
        }
        rel[0] = mean_x - v[0];
        rel[1] = mean_y - v[1];
        rel[2] = -v[2];
        r[0] = rel[0] + f[0];
        r[1] = rel[1] + f[1];
        r[2] = rel[2];
        if (law == 2)
            alpha[p] = np_min(np_max(1.0 - c[p], min_voidage), 1.0);
    }
    if (drag_betas(u_rel, n, 3, law, scale, d, cdinf, nu, alpha, beta) < 0)
        goto done;
    for (Py_ssize_t p = 0; p < n; p++) {
        if (sheltered && !(s[p] >= 0.0 && s[p] <= 1.0)) {  /* as sheltered_drag's check (NaN fails) */
            PyErr_Format(PyExc_ValueError, "shelter must have the shape (%zd,) of the coefficients and lie in [0, 1]",
                         n);
            goto done;
        }
    }
    for (Py_ssize_t p = 0; p < n; p++) {
        const double *v = vp + 3 * p, *f = fl + 2 * p;
        double *tp = t + 3 * p, *ep = e + 3 * p, b = beta[p];
        if (drag_scale != 1.0)
            b *= drag_scale;
        tp[0] = v[0] - f[0];
        tp[1] = v[1] - f[1];
        tp[2] = v[2];
        if (implicit) {
            const double *gp = g + 3 * p;
            double ratio = interval * b / m[p], per_mass = interval / m[p];
            b = b / (1.0 + ratio);
            tp[0] += gp[0] * per_mass;
            tp[1] += (gp[1] + l[p]) * per_mass;
            tp[2] += gp[2] * per_mass;
        }
        if (sheltered) {
            double rest = -(b * (1.0 - s[p]));
            for (int k = 0; k < 3; k++)
                ep[k] = rest * tp[k];
            beta[p] = b * s[p];
        } else {
            for (int k = 0; k < 3; k++)
                ep[k] = 0.0;
            beta[p] = b;
        }
    }
    result = Py_None;
    Py_INCREF(result);
done:
    PyMem_Free(u_rel);
    PyBuffer_Release(&velocity);
    PyBuffer_Release(&u_f);
    PyBuffer_Release(&v_f);
    PyBuffer_Release(&mean_u);
    PyBuffer_Release(&mean_v);
    PyBuffer_Release(&concentration);
    PyBuffer_Release(&y);
    PyBuffer_Release(&mass);
    PyBuffer_Release(&other);
    PyBuffer_Release(&lift);
    PyBuffer_Release(&coefficient);
    PyBuffer_Release(&target);
    PyBuffer_Release(&u_mean_rel);
    PyBuffer_Release(&fluctuation);
    PyBuffer_Release(&voidage);
    PyBuffer_Release(&shelter);
    PyBuffer_Release(&explicit);
    return result;
}

/* The rate of work of the fluctuating drag of n grains [W] into out (n,): dispersion.
 * particle_turbulence_source of the x and y of u_mean_rel (n, 3) and the fluctuations
 * fluctuation (n, 2) with the law of drag_betas (voidage: law 2), times drag_scale unless it
 * is 1 (Coupler._turbulence_work); scratch: 6 n. -1 with a ValueError for a voidage outside
 * (0, 1]. */
static int grain_work(const double *umr, const double *fl, Py_ssize_t n, int law, double scale, double d,
                      double cdinf, double nu, const double *voidage, double drag_scale, double *scratch, double *out)
{
    double *u_total = scratch, *u_mean = scratch + 2 * n, *b_total = scratch + 4 * n, *b_mean = scratch + 5 * n;
    for (Py_ssize_t p = 0; p < n; p++)
        for (int c = 0; c < 2; c++) {
            u_mean[2 * p + c] = umr[3 * p + c];
            u_total[2 * p + c] = umr[3 * p + c] + fl[2 * p + c];
        }
    if (drag_betas(u_total, n, 2, law, scale, d, cdinf, nu, voidage, b_total) < 0
            || drag_betas(u_mean, n, 2, law, scale, d, cdinf, nu, voidage, b_mean) < 0)
        return -1;
    for (Py_ssize_t p = 0; p < n; p++) {
        /* f_total - f_mean, with f = beta u_r */
        double f_x = b_total[p] * u_total[2 * p] - b_mean[p] * u_mean[2 * p];
        double f_y = b_total[p] * u_total[2 * p + 1] - b_mean[p] * u_mean[2 * p + 1];
        double s = -(fl[2 * p] * f_x + fl[2 * p + 1] * f_y);
        out[p] = drag_scale != 1.0 ? s * drag_scale : s;
    }
    return 0;
}

/* A buffer argument that may be None (then buf stays NULL); -1 on failure */
static int optional_buffer(PyObject *object, Py_buffer *view, int flags)
{
    if (object == Py_None)
        return 0;
    return PyObject_GetBuffer(object, view, flags);
}

static void release_optional(Py_buffer *view)
{
    if (view->obj != NULL)
        PyBuffer_Release(view);
}

/* source_cells(faces, folded, y, y_drag, d, y_bottom, depth, index, weight, drag_index, drag_weight,
 *              coefficient, target, previous, explicit, u_mean_rel, fluctuation, voidage,
 *              two_way, setup, work, share, half_kick, grain_volume, law, scale, cdinf, nu, drag_scale,
 *              out) -> (span, drag_span)
 *
 * coupler.Coupler._stencils and _set_fluid_sources up to the sum over the ranks, on a grid of
 * one column (nx = 1) of ny cells (faces, folded: those of stencil_rows):
 *  - the projection entries of the n grains at heights y into index, weight (capacity, n)
 *    rows [0, span) (stencil_rows), and of y_drag (where the drag samples the fluid; None:
 *    y's) into drag_index, drag_weight rows [0, drag_span);
 *  - the per-grain columns of _set_fluid_sources: two_way, K = share beta, pull_x = K t_x and
 *    kick_x = (0, after a setup, or previous_x half_kick) + share explicit_x, else zeros; the
 *    grain volume; with work = 1 the rate of work of the fluctuating drag (grain_work, law
 *    code, scale, cdinf, nu as drag_coefficient takes them, voidage for law 2), with work = 0
 *    zeros, with work = -1 no column (left for later);
 *  - their projection into out (ny, m), m = 4 or 5 columns K, pull_x, kick_x, volume[, work],
 *    the first three with the drag's entries (ProjectionStencil.project: project_column).
 * coefficient (n,), target, previous, explicit, u_mean_rel (n, 3), fluctuation (n, 2) are
 * _Drag's. When a span exceeds the capacity it is returned negative, and out is not written
 * (the caller grows the arrays and calls again; drag_span is span's when span did not fit). */
static PyObject *source_cells(PyObject *self, PyObject *args)
{
    Py_buffer faces, folded, y, y_drag = {0}, index, weight, drag_index = {0}, drag_weight = {0};
    Py_buffer coefficient, target, previous, explicit_, u_mean_rel, fluctuation, voidage = {0}, out;
    PyObject *y_drag_object, *drag_index_object, *drag_weight_object, *voidage_object;
    double d, y_bottom, depth, share, half_kick, grain_volume, scale, cdinf, nu, drag_scale;
    int two_way, setup, work, law;
    PyObject *result = NULL;
    char *scratch = NULL;
    if (!PyArg_ParseTuple(args, "y*y*y*Odddw*w*OOy*y*y*y*y*y*Oiiidddiddddw*", &faces, &folded, &y, &y_drag_object,
                          &d, &y_bottom, &depth, &index, &weight, &drag_index_object, &drag_weight_object,
                          &coefficient, &target, &previous, &explicit_, &u_mean_rel, &fluctuation, &voidage_object,
                          &two_way, &setup, &work, &share, &half_kick, &grain_volume, &law, &scale, &cdinf, &nu,
                          &drag_scale, &out))
        return NULL;
    if (optional_buffer(y_drag_object, &y_drag, PyBUF_SIMPLE) < 0
            || optional_buffer(drag_index_object, &drag_index, PyBUF_WRITABLE) < 0
            || optional_buffer(drag_weight_object, &drag_weight, PyBUF_WRITABLE) < 0
            || optional_buffer(voidage_object, &voidage, PyBUF_SIMPLE) < 0)
        goto done;
    Py_ssize_t nf = faces.len / 8, ny = nf - 1, n = y.len / 8, m = work < 0 ? 4 : 5;
    Py_ssize_t capacity = n ? weight.len / 8 / n : 0;
    int separate = y_drag.obj != NULL;
    if (ny < 1) {
        PyErr_SetString(PyExc_ValueError, "source_cells: no cell (fewer than two faces)");
        goto done;
    }
    if (separate != (drag_index.obj != NULL) || separate != (drag_weight.obj != NULL)) {
        PyErr_SetString(PyExc_ValueError, "source_cells: y_drag, drag_index and drag_weight go together");
        goto done;
    }
    if (work > 0 && law == 2 && voidage.obj == NULL) {
        PyErr_SetString(PyExc_ValueError, "drag law 'di_felice' needs the voidage (1 - C) at each grain");
        goto done;
    }
    if (law < 0 || law > 2) {
        PyErr_Format(PyExc_ValueError, "source_cells: unknown law code %d (0, 1 or 2)", law);
        goto done;
    }
    if (check_size(&folded, nf, 8, "folded") || check_size(&index, capacity * n, sizeof(Py_ssize_t), "index")
            || check_size(&weight, capacity * n, 8, "weight") || check_size(&coefficient, n, 8, "coefficient")
            || check_size(&target, 3 * n, 8, "target") || check_size(&previous, 3 * n, 8, "previous")
            || check_size(&explicit_, 3 * n, 8, "explicit") || check_size(&u_mean_rel, 3 * n, 8, "u_mean_rel")
            || check_size(&fluctuation, 2 * n, 8, "fluctuation") || check_size(&out, ny * m, 8, "out"))
        goto done;
    if (separate && (check_size(&y_drag, n, 8, "y_drag")
                     || check_size(&drag_index, capacity * n, sizeof(Py_ssize_t), "drag_index")
                     || check_size(&drag_weight, capacity * n, 8, "drag_weight")))
        goto done;
    if (voidage.obj != NULL && check_size(&voidage, n, 8, "voidage"))
        goto done;
    /* the stencils' j_lo, j_hi (2 n), the per-grain columns (n m), grain_work's scratch (6 n) and work (n) */
    scratch = PyMem_Malloc((size_t)n * (2 * sizeof(Py_ssize_t) + (size_t)(m + 7) * sizeof(double)) + 1);
    if (scratch == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    Py_ssize_t *lo_hi = (Py_ssize_t *)scratch;
    double *values = (double *)(lo_hi + 2 * n), *work_scratch = values + n * m;
    Py_ssize_t *ix = index.buf, *drag_ix = separate ? drag_index.buf : ix;
    double *w = weight.buf, *drag_w = separate ? drag_weight.buf : w;
    Py_ssize_t span = column_stencil(faces.buf, folded.buf, ny, y.buf, n, d, y_bottom, depth, lo_hi, capacity, ix, w);
    Py_ssize_t drag_span = span;
    if (separate && span >= 0)
        drag_span = column_stencil(faces.buf, folded.buf, ny, y_drag.buf, n, d, y_bottom, depth, lo_hi, capacity,
                                   drag_ix, drag_w);
    if (span < 0 || drag_span < 0) {
        result = Py_BuildValue("nn", span, drag_span);
        goto done;
    }
    /* the per-grain columns (n, m), as _set_fluid_sources fills them */
    const double *beta = coefficient.buf, *t = target.buf, *prev = previous.buf, *ex = explicit_.buf;
    for (Py_ssize_t p = 0; p < n; p++) {
        double *row = values + p * m;
        if (two_way) {
            double K = share * beta[p];
            row[0] = K;
            row[1] = K * t[3 * p];
            double kick = setup ? 0.0 : prev[3 * p] * half_kick;
            kick += share * ex[3 * p];
            row[2] = kick;
        } else {  /* the grains do not act on the fluid */
            row[0] = row[1] = row[2] = 0.0;
        }
        row[3] = grain_volume;
    }
    if (work > 0) {
        double *grain = work_scratch + 6 * n;
        if (grain_work(u_mean_rel.buf, fluctuation.buf, n, law, scale, d, cdinf, nu, voidage.buf, drag_scale,
                       work_scratch, grain))
            goto done;
        for (Py_ssize_t p = 0; p < n; p++)
            values[p * m + 4] = grain[p];
    } else if (work == 0) {  /* the work is not fed back */
        for (Py_ssize_t p = 0; p < n; p++)
            values[p * m + 4] = 0.0;
    }
    double *o = out.buf;
    memset(o, 0, (size_t)(ny * m) * sizeof(double));
    for (Py_ssize_t c = 0; c < m; c++) {
        if (c < 3)
            project_column(drag_ix, drag_w, drag_span, n, values, m, c, o);
        else
            project_column(ix, w, span, n, values, m, c, o);
    }
    result = Py_BuildValue("nn", span, drag_span);
done:
    PyMem_Free(scratch);
    PyBuffer_Release(&faces);
    PyBuffer_Release(&folded);
    PyBuffer_Release(&y);
    release_optional(&y_drag);
    PyBuffer_Release(&index);
    PyBuffer_Release(&weight);
    release_optional(&drag_index);
    release_optional(&drag_weight);
    PyBuffer_Release(&coefficient);
    PyBuffer_Release(&target);
    PyBuffer_Release(&previous);
    PyBuffer_Release(&explicit_);
    PyBuffer_Release(&u_mean_rel);
    PyBuffer_Release(&fluctuation);
    release_optional(&voidage);
    PyBuffer_Release(&out);
    return result;
}

/* numpy's clip of a float64 array (numpy 2.4: NaN stays NaN, -0.0 above a lower bound of 0.0
 * stays -0.0; tests/test_kernels_native.py) */
static inline double np_clip(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }

/* source_block(cells, two_way, a, volume, work, frozen, V, minus_V, rho_V, max_c, out)
 *
 * coupler.Coupler._set_fluid_sources after the sum over the ranks, on a grid of one column of
 * ny cells. cells (ny, m): source_cells' columns summed over the ranks (m = 5 with the work,
 * 4 without: left for later, work None). The averages of SourceAverage.add_volume and
 * add_work with the weight a, in place in volume and work (ny,): A += a (X - A); C =
 * cell_concentration(volume + frozen, V) (clipped to [0, max_c]). two_way: out (7, ny) the
 * source block in the order of cfd.state.SOURCE_FIELDS, F_x = kick_x / minus_V, F_y = 0,
 * S_k = work / rho_V (0 without the work), C, K = K / V, U_p = (pull_x / V) / K where K > 0
 * (else 0), V_p = 0; else out (ny,) C. */
static PyObject *source_block(PyObject *self, PyObject *args)
{
    Py_buffer cells, volume, work = {0}, frozen, V, minus_V, rho_V, out;
    PyObject *work_object;
    int two_way;
    double a, max_c;
    PyObject *result = NULL;
    if (!PyArg_ParseTuple(args, "y*idw*Oy*y*y*y*dw*", &cells, &two_way, &a, &volume, &work_object, &frozen, &V,
                          &minus_V, &rho_V, &max_c, &out))
        return NULL;
    if (optional_buffer(work_object, &work, PyBUF_WRITABLE) < 0)
        goto done;
    Py_ssize_t ny = volume.len / 8, m = work.obj != NULL ? 5 : 4;
    if (check_size(&cells, ny * m, 8, "cells") || (work.obj != NULL && check_size(&work, ny, 8, "work"))
            || check_size(&frozen, ny, 8, "frozen") || check_size(&V, ny, 8, "V")
            || check_size(&minus_V, ny, 8, "minus_V") || check_size(&rho_V, ny, 8, "rho_V")
            || check_size(&out, two_way ? 7 * ny : ny, 8, "out"))
        goto done;
    const double *x = cells.buf, *fr = frozen.buf, *vol = V.buf, *minus = minus_V.buf, *rho_vol = rho_V.buf;
    double *av = volume.buf, *aw = work.buf, *o = out.buf;
    double *F_x = o, *F_y = o + ny, *S_k = o + 2 * ny, *C = two_way ? o + 3 * ny : o, *K = o + 4 * ny,
        *U_p = o + 5 * ny, *V_p = o + 6 * ny;
    for (Py_ssize_t j = 0; j < ny; j++) {
        const double *row = x + j * m;  /* K, pull_x, kick_x, volume[, work] */
        av[j] += a * (row[3] - av[j]);
        if (aw != NULL)
            aw[j] += a * (row[4] - aw[j]);
        C[j] = np_clip((av[j] + fr[j]) / vol[j], 0.0, max_c);
        if (!two_way)
            continue;
        F_x[j] = row[2] / minus[j];  /* -kick / V as kick / (-V): the same number */
        F_y[j] = 0.0;  /* the 1DV fluid has no V equation */
        S_k[j] = aw != NULL ? aw[j] / rho_vol[j] : 0.0;
        K[j] = row[0] / vol[j];
        U_p[j] = K[j] > 0.0 ? row[1] / vol[j] / K[j] : 0.0;
        V_p[j] = 0.0;
    }
    result = Py_None;
    Py_INCREF(result);
done:
    PyBuffer_Release(&cells);
    PyBuffer_Release(&volume);
    release_optional(&work);
    PyBuffer_Release(&frozen);
    PyBuffer_Release(&V);
    PyBuffer_Release(&minus_V);
    PyBuffer_Release(&rho_V);
    PyBuffer_Release(&out);
    return result;
}

/* turbulence_source(index, weight, u_mean_rel, fluctuation, voidage, work, law, scale, d, cdinf,
 *                   nu, drag_scale, a, average, rho_V, out)
 *
 * coupler.Coupler._add_turbulence_source on a grid of one column of ny cells: the rate of
 * work of the n grains (grain_work; work = 0: zeros, not fed back), projected with the
 * entries index, weight (S, n) (project_column), averaged into average (ny,) in place
 * (SourceAverage.add_work with the weight a) and S_k = average / rho_V into out (ny,). */
static PyObject *turbulence_source(PyObject *self, PyObject *args)
{
    Py_buffer index, weight, u_mean_rel, fluctuation, voidage = {0}, average, rho_V, out;
    PyObject *voidage_object;
    int work, law;
    double scale, d, cdinf, nu, drag_scale, a;
    PyObject *result = NULL;
    double *scratch = NULL;
    if (!PyArg_ParseTuple(args, "y*y*y*y*Oiiddddddw*y*w*", &index, &weight, &u_mean_rel, &fluctuation,
                          &voidage_object, &work, &law, &scale, &d, &cdinf, &nu, &drag_scale, &a, &average, &rho_V,
                          &out))
        return NULL;
    if (optional_buffer(voidage_object, &voidage, PyBUF_SIMPLE) < 0)
        goto done;
    Py_ssize_t n = fluctuation.len / 16, ny = average.len / 8, slots = n ? weight.len / 8 / n : 0;
    if (check_size(&index, slots * n, sizeof(Py_ssize_t), "index") || check_size(&weight, slots * n, 8, "weight")
            || check_size(&u_mean_rel, 3 * n, 8, "u_mean_rel") || check_size(&fluctuation, 2 * n, 8, "fluctuation")
            || check_size(&rho_V, ny, 8, "rho_V") || check_size(&out, ny, 8, "out")
            || (voidage.obj != NULL && check_size(&voidage, n, 8, "voidage")))
        goto done;
    if (law < 0 || law > 2) {
        PyErr_Format(PyExc_ValueError, "turbulence_source: unknown law code %d (0, 1 or 2)", law);
        goto done;
    }
    if (work > 0 && law == 2 && voidage.obj == NULL) {
        PyErr_SetString(PyExc_ValueError, "drag law 'di_felice' needs the voidage (1 - C) at each grain");
        goto done;
    }
    const Py_ssize_t *ix = index.buf;
    for (Py_ssize_t q = 0; q < slots * n; q++) {
        if (ix[q] < 0 || ix[q] >= ny) {
            PyErr_SetString(PyExc_IndexError, "turbulence_source: a cell index lies outside the cells");
            goto done;
        }
    }
    /* grain_work's scratch (6 n), the grains' work (n), the cells' (ny) */
    scratch = PyMem_Malloc((size_t)(7 * n + ny) * sizeof(double) + 1);
    if (scratch == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    double *grain = scratch + 6 * n, *cell = grain + n;
    if (work > 0) {
        if (grain_work(u_mean_rel.buf, fluctuation.buf, n, law, scale, d, cdinf, nu, voidage.buf, drag_scale,
                       scratch, grain))
            goto done;
    } else {
        for (Py_ssize_t p = 0; p < n; p++)
            grain[p] = 0.0;
    }
    memset(cell, 0, (size_t)ny * sizeof(double));
    project_column(ix, weight.buf, slots, n, grain, 1, 0, cell);
    double *aw = average.buf, *o = out.buf;
    const double *rho_vol = rho_V.buf;
    for (Py_ssize_t j = 0; j < ny; j++) {
        aw[j] += a * (cell[j] - aw[j]);
        o[j] = aw[j] / rho_vol[j];
    }
    result = Py_None;
    Py_INCREF(result);
done:
    PyMem_Free(scratch);
    PyBuffer_Release(&index);
    PyBuffer_Release(&weight);
    PyBuffer_Release(&u_mean_rel);
    PyBuffer_Release(&fluctuation);
    release_optional(&voidage);
    PyBuffer_Release(&average);
    PyBuffer_Release(&rho_V);
    PyBuffer_Release(&out);
    return result;
}

/* Whether a buffer format is the type ``code`` ('d' float64, 'i' int32) in the machine's byte
 * order: "d", as numpy gives it, or "<d" on a little-endian machine, as ctypes' arrays (the
 * engine's views) give it */
static int native_format(const char *format, char code)
{
    const union { unsigned short word; unsigned char first; } probe = {1};
    if (format == NULL)
        return 0;
    int little = probe.first == 1;
    if (*format == '@' || *format == '=' || (*format == '<' && little) || (*format == '>' && !little))
        format++;
    return format[0] == code && format[1] == '\0';
}

/* An array argument of float64 (code 'd') or int32 ('i') of shape (rows,) (cols = 0) or (rows,
 * cols) (rows or cols < 0: any number, view->shape[0] or [1]), of any strides: the coupler's
 * per-grain arrays are often columns or transposes of others. Its strides in items go to s0
 * (along the rows) and s1 (along the columns; 0 for a vector). */
static int get_array(PyObject *obj, Py_buffer *view, char code, Py_ssize_t rows, Py_ssize_t cols, int writable,
                     Py_ssize_t *s0, Py_ssize_t *s1, const char *name)
{
    int ndim = cols ? 2 : 1;
    Py_ssize_t itemsize = code == 'd' ? 8 : 4;
    if (PyObject_GetBuffer(obj, view, PyBUF_STRIDES | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0)) < 0)
        return -1;
    if (!native_format(view->format, code) || view->itemsize != itemsize) {
        PyErr_Format(PyExc_TypeError, "%s: %s expected, not the buffer format %s", name,
                     code == 'd' ? "float64" : "int32", view->format ? view->format : "B");
        goto fail;
    }
    if (view->ndim != ndim || (rows >= 0 && view->shape[0] != rows)
            || (ndim == 2 && cols >= 0 && view->shape[1] != cols)) {
        if (ndim == 2)
            PyErr_Format(PyExc_ValueError, "%s: shape (%zd, %zd) expected", name, rows, cols);
        else
            PyErr_Format(PyExc_ValueError, "%s: shape (%zd,) expected", name, rows);
        goto fail;
    }
    for (int k = 0; k < ndim; k++) {
        if (view->strides[k] % itemsize != 0) {
            PyErr_Format(PyExc_ValueError, "%s: strides not a multiple of the item size", name);
            goto fail;
        }
    }
    *s0 = view->strides[0] / itemsize;
    *s1 = ndim == 2 ? view->strides[1] / itemsize : 0;
    return 0;
fail:
    PyBuffer_Release(view);
    return -1;
}

/* get_array of float64 */
static int get_doubles(PyObject *obj, Py_buffer *view, Py_ssize_t rows, Py_ssize_t cols, int writable,
                       Py_ssize_t *s0, Py_ssize_t *s1, const char *name)
{
    return get_array(obj, view, 'd', rows, cols, writable, s0, s1, name);
}

static void release_all(Py_buffer **views, int count)
{
    for (int k = 0; k < count; k++)
        if (views[k]->obj != NULL)
            PyBuffer_Release(views[k]);
}

/* numpy's remainder a % b of float64 (npy_remainder, npy_divmod: fmod, then the sign of the
 * divisor; a zero remainder is +0.0 or -0.0 as b) */
static double np_remainder(double a, double b)
{
    double mod = fmod(a, b);
    if (!b)
        return mod;
    if (mod) {
        if ((b < 0) != (mod < 0))
            mod += b;
    } else {
        mod = copysign(0.0, b);
    }
    return mod;
}

/* count_type(types, wanted) -> n: how many of the atom types (int32, any strides) are ``wanted`` */
static PyObject *count_type(PyObject *self, PyObject *args)
{
    PyObject *types_o;
    Py_buffer types = {0};
    Py_ssize_t s0, s1, n = 0;
    int wanted;
    if (!PyArg_ParseTuple(args, "Oi", &types_o, &wanted)
            || get_array(types_o, &types, 'i', -1, 0, 0, &s0, &s1, "types"))
        return NULL;
    const int *t = types.buf;
    for (Py_ssize_t r = 0; r < types.shape[0]; r++)
        n += t[r * s0] == wanted;
    PyBuffer_Release(&types);
    return PyLong_FromSsize_t(n);
}

/* read_grains(types, wanted, x, v, id, length_x, y_origin, crest, rows, ids, position, velocity,
 *             grain_x, grain_y, y_drag) -> below
 *
 * Coupler._read_grains and _drag_height over the engine's per-atom arrays types, id (int32,
 * nlocal) and x, v (nlocal, 3), any strides, into the n = count_type(types, wanted) outputs
 * (contiguous):
 *     rows = (types == wanted).nonzero()[0]          (intp)
 *     position, velocity, ids = x[rows], v[rows], id[rows]
 *     grain_x = position[:, 0] % length_x            (numpy's remainder: np_remainder)
 *     grain_y = position[:, 1] - y_origin
 * and, when crest is a number (not None: sheltered grains) and some y < crest,
 *     y_drag = np.maximum(grain_y, crest)            (below = 1; else y_drag is untouched)
 * (separate arrays, not the rows of one block: numpy's views of rows cost more than arrays) */
static PyObject *read_grains(PyObject *self, PyObject *args)
{
    PyObject *types_o, *x_o, *v_o, *id_o, *crest_o, *result = NULL;
    Py_buffer types = {0}, x = {0}, v = {0}, id = {0}, rows = {0}, ids = {0}, position = {0}, velocity = {0},
        grain_x = {0}, grain_y = {0}, drag_y = {0};
    Py_buffer *views[] = {&types, &x, &v, &id, &rows, &ids, &position, &velocity, &grain_x, &grain_y, &drag_y};
    Py_ssize_t ts0, ts1, xs0, xs1, vs0, vs1, is0, is1;
    int wanted;
    double length_x, y_origin;
    if (!PyArg_ParseTuple(args, "OiOOOddOw*w*w*w*w*w*w*", &types_o, &wanted, &x_o, &v_o, &id_o, &length_x,
                          &y_origin, &crest_o, &rows, &ids, &position, &velocity, &grain_x, &grain_y, &drag_y))
        return NULL;
    Py_ssize_t n = rows.len / (Py_ssize_t)sizeof(Py_ssize_t);
    int sheltered = crest_o != Py_None;
    double crest = sheltered ? PyFloat_AsDouble(crest_o) : 0.0;
    if (sheltered && crest == -1.0 && PyErr_Occurred())
        goto done;
    if (get_array(types_o, &types, 'i', -1, 0, 0, &ts0, &ts1, "types"))
        goto done;
    Py_ssize_t nlocal = types.shape[0];
    if (get_array(id_o, &id, 'i', nlocal, 0, 0, &is0, &is1, "id")
            || get_doubles(x_o, &x, nlocal, 3, 0, &xs0, &xs1, "x")
            || get_doubles(v_o, &v, nlocal, 3, 0, &vs0, &vs1, "v")
            || check_size(&rows, n, sizeof(Py_ssize_t), "rows") || check_size(&ids, n, 4, "ids")
            || check_size(&position, 3 * n, 8, "position") || check_size(&velocity, 3 * n, 8, "velocity")
            || check_size(&grain_x, n, 8, "grain_x") || check_size(&grain_y, n, 8, "grain_y")
            || check_size(&drag_y, n, 8, "y_drag"))
        goto done;
    const int *t = types.buf, *atom_id = id.buf;
    const double *xa = x.buf, *va = v.buf;
    Py_ssize_t *row = rows.buf;
    int *grain_id = ids.buf;
    double *pos = position.buf, *vel = velocity.buf, *gx = grain_x.buf, *gy = grain_y.buf, *y_drag = drag_y.buf;
    Py_ssize_t p = 0;
    int below = 0;
    for (Py_ssize_t r = 0; r < nlocal; r++) {
        if (t[r * ts0] != wanted)
            continue;
        if (p == n) {
            PyErr_SetString(PyExc_ValueError, "read_grains: more grains of the type than rows");
            goto done;
        }
        row[p] = r;
        grain_id[p] = atom_id[r * is0];
        for (int c = 0; c < 3; c++) {
            pos[3 * p + c] = xa[r * xs0 + c * xs1];
            vel[3 * p + c] = va[r * vs0 + c * vs1];
        }
        gx[p] = np_remainder(pos[3 * p], length_x);
        gy[p] = pos[3 * p + 1] - y_origin;
        below |= sheltered && gy[p] < crest;
        p++;
    }
    if (p != n) {
        PyErr_SetString(PyExc_ValueError, "read_grains: fewer grains of the type than rows");
        goto done;
    }
    if (below)
        for (p = 0; p < n; p++)
            y_drag[p] = np_max(gy[p], crest);
    result = PyBool_FromLong(below);
done:
    release_all(views, 11);
    return result;
}

/* write_drag(seen, target, coefficient, explicit, lift, previous, steps, timestep, setup, rows,
 *            hook, force, impulse)
 *
 * Coupler._write_drag and grains.interval_impulse for n grains: seen (n, 2), target, explicit,
 * previous (n, 3), coefficient, lift (n,), any strides; rows (intp, n) of the engine's drag
 * hook (nlocal, 3), written; force, impulse (n, 3) contiguous outputs:
 *     force[:, :2] = seen - target[:, :2];  force[:, 2] = 0.0 - target[:, 2]
 *     force *= coefficient[:, None];  force += explicit
 *     written = force.copy();  written[:, 1] += lift
 *     impulse = steps * timestep * written                              (setup)
 *             = timestep * ((steps - 0.5) * written + 0.5 * previous)  (else)
 *     hook[rows] = written */
static PyObject *write_drag(PyObject *self, PyObject *args)
{
    PyObject *seen_o, *target_o, *coefficient_o, *explicit_o, *lift_o, *previous_o, *hook_o, *result = NULL;
    Py_buffer seen = {0}, target = {0}, coefficient = {0}, explicit = {0}, lift = {0}, previous = {0}, hook = {0},
        rows = {0}, force = {0}, impulse = {0};
    Py_buffer *views[] = {&seen, &target, &coefficient, &explicit, &lift, &previous, &hook, &rows, &force, &impulse};
    double steps, timestep;
    int setup;
    Py_ssize_t ss0, ss1, ts0, ts1, cs0, cs1, es0, es1, ls0, ls1, ps0, ps1, hs0, hs1;
    if (!PyArg_ParseTuple(args, "OOOOOOddpy*Ow*w*", &seen_o, &target_o, &coefficient_o, &explicit_o, &lift_o,
                          &previous_o, &steps, &timestep, &setup, &rows, &hook_o, &force, &impulse))
        return NULL;
    Py_ssize_t n = rows.len / (Py_ssize_t)sizeof(Py_ssize_t);
    if (check_size(&rows, n, sizeof(Py_ssize_t), "rows") || check_size(&force, 3 * n, 8, "force")
            || check_size(&impulse, 3 * n, 8, "impulse")
            || get_doubles(seen_o, &seen, n, 2, 0, &ss0, &ss1, "seen")
            || get_doubles(target_o, &target, n, 3, 0, &ts0, &ts1, "target")
            || get_doubles(coefficient_o, &coefficient, n, 0, 0, &cs0, &cs1, "coefficient")
            || get_doubles(explicit_o, &explicit, n, 3, 0, &es0, &es1, "explicit")
            || get_doubles(lift_o, &lift, n, 0, 0, &ls0, &ls1, "lift")
            || get_doubles(previous_o, &previous, n, 3, 0, &ps0, &ps1, "previous"))
        goto done;
    if (get_doubles(hook_o, &hook, -1, 3, 1, &hs0, &hs1, "hook"))
        goto done;
    Py_ssize_t nlocal = hook.shape[0];
    const Py_ssize_t *row = rows.buf;
    for (Py_ssize_t p = 0; p < n; p++) {
        if (row[p] < 0 || row[p] >= nlocal) {
            PyErr_SetString(PyExc_IndexError, "write_drag: a row lies outside the drag hook");
            goto done;
        }
    }
    const double *s = seen.buf, *t = target.buf, *b = coefficient.buf, *e = explicit.buf, *l = lift.buf,
        *prev = previous.buf;
    double *h = hook.buf, *f = force.buf, *imp = impulse.buf;
    double whole = steps * timestep, share = steps - 0.5;
    for (Py_ssize_t p = 0; p < n; p++) {
        double beta = b[p * cs0];
        for (int c = 0; c < 3; c++) {
            double t_c = t[p * ts0 + c * ts1];
            double fc = c < 2 ? s[p * ss0 + c * ss1] - t_c : 0.0 - t_c;
            fc *= beta;
            fc += e[p * es0 + c * es1];
            f[3 * p + c] = fc;
            double written = c == 1 ? fc + l[p * ls0] : fc;
            imp[3 * p + c] = setup ? whole * written : timestep * (share * written + 0.5 * prev[p * ps0 + c * ps1]);
            h[row[p] * hs0 + c * hs1] = written;
        }
    }
    result = Py_None;
    Py_INCREF(result);
done:
    release_all(views, 10);
    return result;
}

/* record_exchange(velocity, position, seen, shelter, fluctuation, impulse, u, v, w, z, fluid_u,
 *                 fluid_v, impulse_sum)
 *
 * The per-grain part of Coupler._record_exchange for n grains: velocity, position, impulse
 * (n, 3), seen, fluctuation (n, 2), shelter (n,), any strides; u, v, w, z, fluid_u, fluid_v
 * (n,) and impulse_sum (2,) contiguous outputs:
 *     u, v, w = velocity.T;  z = position[:, 2]
 *     fluid_u, fluid_v = (seen * shelter[:, None] + fluctuation).T
 *     impulse_sum = impulse[:, :2].sum(axis=0)
 * numpy reduces axis 0 of an (n, 2) array of rows of 3 by adding the rows in turn to the
 * identity 0.0 (not pairwise: the inner loop runs along the 2 columns; tests/
 * test_kernels_native.py checks n = 0 to 300, 1000 and 5000). */
static PyObject *record_exchange(PyObject *self, PyObject *args)
{
    PyObject *velocity_o, *position_o, *seen_o, *shelter_o, *fluctuation_o, *impulse_o, *result = NULL;
    Py_buffer velocity = {0}, position = {0}, seen = {0}, shelter = {0}, fluctuation = {0}, impulse = {0}, u = {0},
        v = {0}, w = {0}, z = {0}, fluid_u = {0}, fluid_v = {0}, impulse_sum = {0};
    Py_buffer *views[] = {&velocity, &position, &seen, &shelter, &fluctuation, &impulse, &u, &v, &w, &z, &fluid_u,
                          &fluid_v, &impulse_sum};
    Py_buffer *outputs[] = {&u, &v, &w, &z, &fluid_u, &fluid_v};
    Py_ssize_t vs0, vs1, xs0, xs1, ss0, ss1, hs0, hs1, fs0, fs1, is0, is1;
    if (!PyArg_ParseTuple(args, "OOOOOOw*w*w*w*w*w*w*", &velocity_o, &position_o, &seen_o, &shelter_o,
                          &fluctuation_o, &impulse_o, &u, &v, &w, &z, &fluid_u, &fluid_v, &impulse_sum))
        return NULL;
    Py_ssize_t n = u.len / 8;
    for (int k = 0; k < 6; k++)
        if (check_size(outputs[k], n, 8, "the sample's arrays"))
            goto done;
    if (check_size(&impulse_sum, 2, 8, "impulse_sum")
            || get_doubles(velocity_o, &velocity, n, 3, 0, &vs0, &vs1, "velocity")
            || get_doubles(position_o, &position, n, 3, 0, &xs0, &xs1, "position")
            || get_doubles(seen_o, &seen, n, 2, 0, &ss0, &ss1, "seen")
            || get_doubles(shelter_o, &shelter, n, 0, 0, &hs0, &hs1, "shelter")
            || get_doubles(fluctuation_o, &fluctuation, n, 2, 0, &fs0, &fs1, "fluctuation")
            || get_doubles(impulse_o, &impulse, n, 3, 0, &is0, &is1, "impulse"))
        goto done;
    const double *vel = velocity.buf, *pos = position.buf, *s = seen.buf, *sh = shelter.buf, *fl = fluctuation.buf,
        *imp = impulse.buf;
    double *out[6], *sum = impulse_sum.buf;
    for (int k = 0; k < 6; k++)
        out[k] = outputs[k]->buf;
    double sum_x = 0.0, sum_y = 0.0;
    for (Py_ssize_t p = 0; p < n; p++) {
        for (int c = 0; c < 3; c++)
            out[c][p] = vel[p * vs0 + c * vs1];
        out[3][p] = pos[p * xs0 + 2 * xs1];
        for (int c = 0; c < 2; c++) {
            double fluid = s[p * ss0 + c * ss1] * sh[p * hs0];
            fluid += fl[p * fs0 + c * fs1];
            out[4 + c][p] = fluid;
        }
        sum_x += imp[p * is0];
        sum_y += imp[p * is0 + is1];
    }
    sum[0] = sum_x;
    sum[1] = sum_y;
    result = Py_None;
    Py_INCREF(result);
done:
    release_all(views, 13);
    return result;
}

/* fluid_impulse(force_x, force_y, volumes, dt, out) -> done
 *
 * cfd.state.AppliedExchange.impulse, as Coupler._record_exchange takes it: out (2,) =
 *     np.array([np.sum(force_x * volumes), np.sum(force_y * volumes)]) * dt
 * for float64 arrays of one shape (ny, nx), all C-contiguous: numpy's product is then
 * C-contiguous and its sum the pairwise sum of its ny nx values in memory order (numpy_sum).
 * Other layouts (numpy's order would follow them) return False with out untouched: the caller
 * takes numpy's. */
static PyObject *fluid_impulse(PyObject *self, PyObject *args)
{
    PyObject *fx_o, *fy_o, *volumes_o, *result = NULL;
    Py_buffer fx = {0}, fy = {0}, volumes = {0}, out = {0};
    Py_buffer *views[] = {&fx, &fy, &volumes, &out};
    Py_ssize_t s0, s1;
    double dt, *product = NULL;
    if (!PyArg_ParseTuple(args, "OOOdw*", &fx_o, &fy_o, &volumes_o, &dt, &out))
        return NULL;
    if (check_size(&out, 2, 8, "out") || get_doubles(volumes_o, &volumes, -1, -1, 0, &s0, &s1, "volumes"))
        goto done;
    Py_ssize_t ny = volumes.shape[0], nx = volumes.shape[1], cells = ny * nx;
    if (get_doubles(fx_o, &fx, ny, nx, 0, &s0, &s1, "force_x")
            || get_doubles(fy_o, &fy, ny, nx, 0, &s0, &s1, "force_y"))
        goto done;
    if (!PyBuffer_IsContiguous(&fx, 'C') || !PyBuffer_IsContiguous(&fy, 'C') || !PyBuffer_IsContiguous(&volumes, 'C')) {
        result = Py_False;
        Py_INCREF(result);
        goto done;
    }
    product = PyMem_Malloc((size_t)(cells ? cells : 1) * sizeof(double));
    if (product == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    const double *f[2] = {fx.buf, fy.buf}, *vol = volumes.buf;
    double *o = out.buf, sums[2];
    for (int c = 0; c < 2; c++) {
        for (Py_ssize_t k = 0; k < cells; k++)
            product[k] = f[c][k] * vol[k];
        sums[c] = numpy_sum(product, cells);
    }
    o[0] = sums[0] * dt;
    o[1] = sums[1] * dt;
    result = Py_True;
    Py_INCREF(result);
done:
    PyMem_Free(product);
    release_all(views, 4);
    return result;
}

static PyMethodDef methods[] = {
    {"interpolate_rows", interpolate_rows, METH_VARARGS, "exchange.interpolate_stack on one column (nx = 1)"},
    {"stencil_rows", stencil_rows, METH_VARARGS, "exchange._projection_entries on one column (nx = 1)"},
    {"project", project, METH_VARARGS, "exchange.ProjectionStencil.project"},
    {"gather", gather, METH_VARARGS, "exchange.ProjectionStencil.gather"},
    {"drag_coefficient", drag_coefficient, METH_VARARGS, "drag.drag_coefficient"},
    {"expired_eddies", expired_eddies, METH_VARARGS, "the expired eddies of dispersion.EddyDispersion.sample"},
    {"fluctuations", fluctuations, METH_VARARGS, "dispersion.EddyDispersion.sample after its draws"},
    {"non_drag_forces", non_drag_forces, METH_VARARGS, "coupler.grains.NonDragForces.estimate"},
    {"profiles", profiles, METH_VARARGS, "the profile bins of statistics.ParticleStatistics.record"},
    {"collisions", collisions, METH_VARARGS, "statistics.ParticleStatistics._collisions"},
    {"column_budget", column_budget, METH_VARARGS, "the sums of coupler.budget.ColumnBudget.accumulate"},
    {"fluid_fields", fluid_fields, METH_VARARGS, "coupler.fields.FluidFieldCache._compute"},
    {"drag_terms", drag_terms, METH_VARARGS, "coupler.grains.drag_terms (the per-grain arithmetic of Coupler._drag)"},
    {"source_cells", source_cells, METH_VARARGS, "Coupler._stencils, _set_fluid_sources before the rank sum"},
    {"source_block", source_block, METH_VARARGS, "Coupler._set_fluid_sources after the rank sum"},
    {"turbulence_source", turbulence_source, METH_VARARGS, "Coupler._add_turbulence_source"},
    {"count_type", count_type, METH_VARARGS, "how many atoms are of a type (coupler.Coupler._read_grains)"},
    {"read_grains", read_grains, METH_VARARGS, "coupler.Coupler._read_grains"},
    {"write_drag", write_drag, METH_VARARGS, "coupler.Coupler._write_drag"},
    {"record_exchange", record_exchange, METH_VARARGS, "the per-grain part of coupler.Coupler._record_exchange"},
    {"fluid_impulse", fluid_impulse, METH_VARARGS, "cfd.state.AppliedExchange.impulse of C-contiguous arrays"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_native",
    "Compiled loops of the exchange kernels (coupling.kernels.native).", -1, methods,
};

PyMODINIT_FUNC PyInit__native(void)
{
    return PyModule_Create(&module);
}
