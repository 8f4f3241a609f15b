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
 *   fluctuations       dispersion.EddyDispersion.sample after its draws (correlated_fluctuations
 *                      of the held draws, and the lifetimes counted down)
 *   non_drag_forces    coupler.grains.NonDragForces.estimate (the loop of the coupler's
 *                      grain side that the implicit drag needs)
 *   profiles           driver.statistics.ParticleStatistics.record (the profile bins and the
 *                      moving grains' u)
 *   collisions         driver.statistics.ParticleStatistics._collisions (the hop tracker, the
 *                      bed collisions, their histograms and the hop sums)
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
 * Python wrappers, which are the only callers. The coupler's loops (read_grains and below)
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
    const double *fa = faces.buf, *ff = folded.buf, *yp = y.buf;
    double half = 0.5 * d, y_min = y_bottom - half, y_max = depth + half;
    lo_hi = PyMem_Malloc(2 * (size_t)(n ? n : 1) * sizeof(Py_ssize_t));
    if (lo_hi == NULL) {
        PyErr_NoMemory();
        goto done;
    }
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
    if (span > capacity) {
        result = PyLong_FromSsize_t(-span);
        goto done;
    }
    Py_ssize_t *ix = index.buf;
    double *w = weight.buf;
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
    result = PyLong_FromSsize_t(span);
done:
    PyMem_Free(lo_hi);
    PyBuffer_Release(&faces);
    PyBuffer_Release(&folded);
    PyBuffer_Release(&y);
    PyBuffer_Release(&index);
    PyBuffer_Release(&weight);
    return result;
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
        for (Py_ssize_t p = 0; p < n; p++) {
            double value = v[p * m + c];
            for (Py_ssize_t s = 0; s < slots; s++)
                o[ix[s * n + p] * m + c] += value * w[s * n + p];
        }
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
    const double *ur = u.buf, *a = alpha.buf;
    double *o = out.buf;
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
                goto done;
            }
            double re_s = ap * speed * d / nu;
            double t = 1.5 - log10(re_s);
            double chi = 3.7 - 0.65 * exp(-0.5 * (t * t));
            o[p] = scale_d * pow(ap, 1.0 - chi) * (0.3969 * re_s + 6.048 * sqrt(re_s) + 23.04);
        }
    }
    result = Py_None;
    Py_INCREF(result);
done:
    PyBuffer_Release(&u);
    PyBuffer_Release(&out);
    if (alpha.obj != NULL)
        PyBuffer_Release(&alpha);
    return result;
}

/* fluctuations(ids, r_u, r_2, remaining, k, nu_t, dUdy, c_u, c_v, max_correlation, dt, u, v)
 *
 * dispersion.correlated_fluctuations of the held draws r_u[ids], r_2[ids] (per-id arrays) and
 * the turbulence at the grains k, nu_t, dUdy (n,), into u and v (n,); then remaining[ids] -= dt
 * (EddyDispersion.sample after its draws). ids: intp, unique, inside the per-id arrays. */
static PyObject *fluctuations(PyObject *self, PyObject *args)
{
    Py_buffer ids, r_u, r_2, remaining, k, nu_t, dudy, u, v;
    double c_u, c_v, max_correlation, dt;
    PyObject *result = NULL;
    if (!PyArg_ParseTuple(args, "y*y*y*w*y*y*y*ddddw*w*", &ids, &r_u, &r_2, &remaining, &k, &nu_t, &dudy,
                          &c_u, &c_v, &max_correlation, &dt, &u, &v))
        return NULL;
    Py_ssize_t n = ids.len / (Py_ssize_t)sizeof(Py_ssize_t), size = r_u.len / 8;
    if (check_size(&ids, n, sizeof(Py_ssize_t), "ids") || check_size(&r_2, size, 8, "r_2")
            || check_size(&remaining, size, 8, "remaining") || check_size(&k, n, 8, "k")
            || check_size(&nu_t, n, 8, "nu_t") || check_size(&dudy, n, 8, "dUdy") || check_size(&u, n, 8, "u")
            || check_size(&v, n, 8, "v"))
        goto done;
    const Py_ssize_t *id = ids.buf;
    const double *ru = r_u.buf, *r2 = r_2.buf, *kk = k.buf, *nu = nu_t.buf, *s = dudy.buf;
    double *left = remaining.buf, *uo = u.buf, *vo = v.buf;
    for (Py_ssize_t p = 0; p < n; p++) {
        if (id[p] < 0 || id[p] >= size) {
            PyErr_SetString(PyExc_IndexError, "fluctuations: an id lies outside the per-id arrays");
            goto done;
        }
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
    PyBuffer_Release(&r_u);
    PyBuffer_Release(&r_2);
    PyBuffer_Release(&remaining);
    PyBuffer_Release(&k);
    PyBuffer_Release(&nu_t);
    PyBuffer_Release(&dudy);
    PyBuffer_Release(&u);
    PyBuffer_Release(&v);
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
    {"fluctuations", fluctuations, METH_VARARGS, "dispersion.EddyDispersion.sample after its draws"},
    {"non_drag_forces", non_drag_forces, METH_VARARGS, "coupler.grains.NonDragForces.estimate"},
    {"profiles", profiles, METH_VARARGS, "the profile bins of statistics.ParticleStatistics.record"},
    {"collisions", collisions, METH_VARARGS, "statistics.ParticleStatistics._collisions"},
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
