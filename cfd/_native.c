/* Compiled loops of the 1DV fluid step (cfd/native.py; README "Speed").
 *
 *   momentum_1dv   step 1 of solver.FlowModel.begin_step on a grid of one column (nx = 1):
 *                  the momentum predictor with the wall stress and the drag implicit, and
 *                  the force the equation applied;
 *   momentum_terms_1dv   solver.FlowModel.momentum_terms on one column;
 *   complete_1dv   solver.FlowModel._complete_step on a grid of one column (nx = 1):
 *                  the wall function's u*, P_k (kepsilon.shear_production), G
 *                  (kepsilon.buoyant_production), the source split
 *                  (kepsilon.turbulence_source_split), the wall and lid values
 *                  (boundary.wall_turbulence, boundary.surface_dissipation), the two
 *                  implicit steps (FlowModel._scalar_step, the eps one with
 *                  operators.power_law_gradient_weight) and the floors;
 *   sources_pass   the checks of state.Sources._install on its block (finite, C in range,
 *                  K >= 0), in one loop;
 *   state_pass     the checks of state.FlowState on its fields (finite, k and eps > 0), in
 *                  one loop.
 *
 * The same floating-point operations in the same order as the numpy code. With nx = 1
 * every x-difference of that code is 0.0 exactly and V is 0.0 (the 1DV model keeps it so):
 * the terms they make are kept here as the additions of 0.0 numpy does, or left out where
 * leaving them out gives the same bits (2 (dU/dx)^2 + 2 (dV/dy)^2 = 0.0 added to the shear
 * term; a cell field averaged to its own x-face, 0.5 (a + a) = a). The tridiagonal systems
 * are solved as LAPACK's dgtsv does (Gaussian elimination with partial pivoting, the
 * reference algorithm), which the numpy code calls for one column. The arithmetic gives
 * numpy's bits when the compiler fuses no multiply-add (built with -ffp-contract=off,
 * setup.py); log and pow are the C library's, which may differ from numpy's own vectorised
 * ones in the last bit (tests/test_cfd_native.py states the bound). Constants that numpy
 * computes with a log or a sqrt of grid or configuration numbers alone (log(30 y_1/k_s),
 * log(y_b/y_a), sqrt(C_mu)) are passed in, computed by numpy.
 *
 * Arrays are C-contiguous float64 buffers, outputs preallocated by the caller; sizes are
 * checked here, dtypes by the Python wrapper (cfd/native.py), the only caller.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

/* numpy's maximum and minimum: NaN propagates */
static inline double np_max(double a, double b) { return (a >= b || a != a) ? a : b; }
static inline double np_min(double a, double b) { return (a <= b || a != a) ? a : b; }
static inline double np_sign(double a) { return a > 0.0 ? 1.0 : (a < 0.0 ? -1.0 : (a == 0.0 ? 0.0 : a)); }

/* the scalars of complete_1dv, in this order (cfd/native.py: PARAMETERS) */
enum {
    P_DT, P_NU, P_SIGMA_K, P_SIGMA_EPS, P_C1, P_C2, P_C3, P_KAPPA, P_Y1, P_WALL_LOG,
    P_BUOYANCY, P_S_C, P_SQRT_C_MU, P_KAPPA_Y1, P_C_MU_34, P_LENGTH_MAX, P_SURFACE_LENGTH,
    P_TOP_HALF_DY, P_K_FLOOR, P_EPS_FLOOR, P_SMOOTH_E, P_SUBLAYER_Y_PLUS, P_SMOOTH_WALL,
    P_DAMPED_SURFACE, P_SMOOTH_ITERATIONS, P_COUNT
};

/* The geometry of the grid, one buffer (cfd/native.py: geometry): the offsets of its parts */
typedef struct {
    const double *dy, *dyc, *heights, *face_heights, *face_weight, *log_y, *eps_weight;
    const double *g_below, *g_centre, *g_above, *g_h;
} Geometry;

static Py_ssize_t geometry_size(Py_ssize_t ny) { return 3 * ny + 5 * (ny - 1) + 3 * (ny - 2); }

static Geometry geometry_of(const double *g, Py_ssize_t ny)
{
    Geometry out;
    out.dy = g;                    g += ny;
    out.dyc = g;                   g += ny - 1;
    out.heights = g;               g += ny;
    out.face_heights = g;          g += ny - 1;
    out.face_weight = g;           g += ny - 1;
    out.log_y = g;                 g += ny - 1;
    out.eps_weight = g;            g += ny;
    out.g_below = g;               g += ny - 2;
    out.g_centre = g;              g += ny - 2;
    out.g_above = g;               g += ny - 2;
    out.g_h = g;
    return out;
}

/* operators.log_mean of two numbers */
static inline double log_mean(double a, double b)
{
    double ratio = b / a;
    if (fabs(ratio - 1.0) < 1e-6)
        return 0.5 * (a + b);
    return (b - a) / log(ratio);
}

/* LAPACK's dgtsv for one right-hand side (the reference algorithm): dl (n - 1), d (n),
 * du (n - 1), b (n) overwritten, the solution in b; returns dgtsv's info (0: solved, i > 0:
 * U(i, i) is exactly zero) */
static Py_ssize_t gtsv(Py_ssize_t n, double *dl, double *d, double *du, double *b)
{
    double fact, temp;
    for (Py_ssize_t i = 0; i < n - 2; i++) {
        if (fabs(d[i]) >= fabs(dl[i])) {  /* no row interchange */
            if (d[i] != 0.0) {
                fact = dl[i] / d[i];
                d[i + 1] = d[i + 1] - fact * du[i];
                b[i + 1] = b[i + 1] - fact * b[i];
            } else {
                return i + 1;
            }
            dl[i] = 0.0;
        } else {  /* interchange rows i and i + 1 */
            fact = d[i] / dl[i];
            d[i] = dl[i];
            temp = d[i + 1];
            d[i + 1] = du[i] - fact * temp;
            dl[i] = du[i + 1];
            du[i + 1] = -fact * dl[i];
            du[i] = temp;
            temp = b[i];
            b[i] = b[i + 1];
            b[i + 1] = temp - fact * b[i + 1];
        }
    }
    if (n > 1) {
        Py_ssize_t i = n - 2;
        if (fabs(d[i]) >= fabs(dl[i])) {
            if (d[i] != 0.0) {
                fact = dl[i] / d[i];
                d[i + 1] = d[i + 1] - fact * du[i];
                b[i + 1] = b[i + 1] - fact * b[i];
            } else {
                return i + 1;
            }
        } else {
            fact = d[i] / dl[i];
            d[i] = dl[i];
            temp = d[i + 1];
            d[i + 1] = du[i] - fact * temp;
            du[i] = temp;
            temp = b[i];
            b[i] = b[i + 1];
            b[i + 1] = temp - fact * b[i + 1];
        }
    }
    if (d[n - 1] == 0.0)
        return n;
    b[n - 1] = b[n - 1] / d[n - 1];
    if (n > 1)
        b[n - 2] = (b[n - 2] - du[n - 2] * b[n - 1]) / d[n - 2];
    for (Py_ssize_t i = n - 3; i >= 0; i--)
        b[i] = (b[i] - du[i] * b[i + 1] - dl[i] * b[i + 2]) / d[i];
    return 0;
}

/* FlowModel._scalar_step on one column: alpha (ny - 1) holds dt D / dyc at the interior
 * faces on entry (without the fluid fraction); explicit and implicit the split sources;
 * top_coef > 0 adds the lid's Dirichlet value top_value; the result in out. work: 3 ny. */
static Py_ssize_t scalar_step(Py_ssize_t ny, const Geometry *geo, const double *phi, const double *fraction,
                              double *alpha, const double *explicit_, const double *implicit_, double dt,
                              double bottom_value, double top_coef, double top_value, double *out,
                              double *work)
{
    double *lower = work, *diag = work + ny, *upper = work + 2 * ny;
    const double *dy = geo->dy;
    for (Py_ssize_t j = 0; j < ny; j++)
        out[j] = fraction[j] * phi[j] + dt * (fraction[j] * explicit_[j]);
    for (Py_ssize_t j = 0; j < ny - 1; j++)
        alpha[j] = alpha[j] * (0.5 * (fraction[j + 1] + fraction[j]));
    /* _diffusion_rows: below[j] = alpha[j - 1] (0 at j = 0), above[j] = alpha[j] (0 at the top) */
    for (Py_ssize_t j = 0; j < ny; j++) {
        double below = j > 0 ? alpha[j - 1] : 0.0;
        double above = j < ny - 1 ? alpha[j] : 0.0;
        lower[j] = -below / dy[j];
        diag[j] = fraction[j] + (below + above) / dy[j];
        upper[j] = -above / dy[j];
        diag[j] += dt * (fraction[j] * implicit_[j]);
    }
    if (top_coef >= 0.0) {
        diag[ny - 1] += top_coef;
        out[ny - 1] += top_coef * top_value;
    }
    diag[0] = 1.0;
    upper[0] = 0.0;
    out[0] = bottom_value;
    return gtsv(ny, lower + 1, diag, upper, out);
}

/* complete_1dv(geometry, parameters, k, eps, U, nu_t, C, S_k, fraction, k_out, eps_out, work)
 *
 * Every array of ny values but geometry (cfd/native.py) and work (12 ny); parameters the
 * P_COUNT scalars of the enum above. Returns (u_star, info): the wall function's u* of U[0]
 * and 0, or dgtsv's info of the system that failed (1: k, 2: eps) times ny + its info. */
static PyObject *complete_1dv(PyObject *self, PyObject *args)
{
    Py_buffer gb, pb, kb, eb, ub, ntb, cb, skb, fb, kob, eob, wb;
    PyObject *result = NULL;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*y*y*y*w*w*w*", &gb, &pb, &kb, &eb, &ub, &ntb, &cb, &skb, &fb, &kob,
                          &eob, &wb))
        return NULL;
    Py_ssize_t ny = kb.len / 8;
    if (ny < 3) {
        PyErr_SetString(PyExc_ValueError, "complete_1dv: fewer than three cells");
        goto done;
    }
    if (gb.len != geometry_size(ny) * 8 || pb.len != P_COUNT * 8 || eb.len != ny * 8 || ub.len != ny * 8
            || ntb.len != ny * 8 || cb.len != ny * 8 || skb.len != ny * 8 || fb.len != ny * 8 || kob.len != ny * 8
            || eob.len != ny * 8 || wb.len < 12 * ny * 8) {
        PyErr_SetString(PyExc_ValueError, "complete_1dv: buffer sizes do not match the grid");
        goto done;
    }
    const double *p = pb.buf;
    const Geometry geo = geometry_of(gb.buf, ny);
    const double *k = kb.buf, *eps = eb.buf, *U = ub.buf, *nu_t = ntb.buf, *C = cb.buf, *S_k = skb.buf;
    const double *fraction = fb.buf;
    double *k_new = kob.buf, *eps_new = eob.buf;
    double *w = wb.buf;
    double *tau = w, *k_exp = w + ny + 1, *k_imp = w + 2 * ny + 1, *e_exp = w + 3 * ny + 1;
    double *e_imp = w + 4 * ny + 1, *alpha = w + 5 * ny + 1, *rows = w + 6 * ny + 1;  /* rows: 3 ny */
    double *P_k = w + 9 * ny + 1, *G = w + 10 * ny + 1;  /* up to 11 ny + 1 <= 12 ny */
    const double dt = p[P_DT], nu = p[P_NU];

    /* the wall function's u* of the new first-cell velocity (FlowModel.wall_shear_velocity) */
    double U1 = U[0], u_star;
    if (p[P_SMOOTH_WALL] != 0.0) {  /* boundary.smooth_wall_shear_velocity */
        double speed = fabs(U1), y1 = p[P_Y1];
        double u_lam = sqrt(nu * speed / y1);
        double us = np_max(u_lam, 1e-12);
        int iterations = (int)p[P_SMOOTH_ITERATIONS];
        for (int it = 0; it < iterations; it++) {
            double y_plus = np_max(us * y1 / nu, p[P_SUBLAYER_Y_PLUS]);
            us = p[P_KAPPA] * speed / log(p[P_SMOOTH_E] * y_plus);
        }
        int in_sublayer = u_lam * y1 / nu < p[P_SUBLAYER_Y_PLUS];
        u_star = np_sign(U1) * (in_sublayer ? u_lam : us);
    } else {  /* boundary.rough_wall_shear_velocity */
        u_star = p[P_KAPPA] * U1 / p[P_WALL_LOG];
    }

    /* P_k = nu_t S^2 (kepsilon.shear_production, strain_rate_squared, shear_stress_at_corners) */
    tau[0] = u_star * fabs(u_star);
    for (Py_ssize_t j = 1; j < ny; j++) {
        double gamma_corner = log_mean(nu + nu_t[j - 1], nu + nu_t[j]);
        tau[j] = gamma_corner * ((U[j] - U[j - 1]) / geo.dyc[j - 1] + 0.0);
    }
    tau[ny] = 0.0;
    for (Py_ssize_t j = 0; j < ny; j++) {
        double rate = 0.5 * (tau[j + 1] + tau[j]) / (nu + nu_t[j]);
        P_k[j] = nu_t[j] * (rate * rate);
    }
    /* G (kepsilon.buoyant_production, concentration_gradient) */
    for (Py_ssize_t j = 0; j < ny; j++) {
        double gradient;
        if (j == 0)
            gradient = (C[1] - C[0]) / geo.g_h[0];
        else if (j == ny - 1)
            gradient = (C[ny - 1] - C[ny - 2]) / geo.g_h[ny - 2];
        else
            gradient = geo.g_below[j - 1] * C[j - 1] + geo.g_centre[j - 1] * C[j] + geo.g_above[j - 1] * C[j + 1];
        G[j] = p[P_BUOYANCY] * nu_t[j] / p[P_S_C] * gradient;
    }
    /* the split sources (kepsilon.turbulence_source_split of S_k / alpha), the eps ones
     * times the cell-mean weight */
    for (Py_ssize_t j = 0; j < ny; j++) {
        double s = S_k[j] / fraction[j];
        double g_pos = np_max(G[j], 0.0), g_neg = np_max(-G[j], 0.0);
        double s_pos = np_max(s, 0.0), s_neg = np_max(-s, 0.0);
        double inv_k = 1.0 / k[j];
        k_exp[j] = P_k[j] + g_pos + s_pos;
        k_imp[j] = (eps[j] + g_neg + s_neg) * inv_k;
        e_exp[j] = eps[j] * inv_k * (p[P_C1] * P_k[j] + p[P_C3] * g_pos + s_pos);
        e_imp[j] = (p[P_C2] * eps[j] + p[P_C3] * g_neg + s_neg) * inv_k;
        e_exp[j] = e_exp[j] * geo.eps_weight[j];
        e_imp[j] = e_imp[j] * geo.eps_weight[j];
    }
    /* the wall values (boundary.wall_turbulence) */
    double u2 = u_star * u_star;
    double k_wall = np_max(u2 / p[P_SQRT_C_MU], p[P_K_FLOOR]);
    double eps_wall = fabs(u_star) * u2 / p[P_KAPPA_Y1];
    Py_ssize_t info;

    /* k: diffusivity nu + nu_t/sigma_k at the faces, nu_t their plain mean */
    for (Py_ssize_t j = 0; j < ny - 1; j++)
        alpha[j] = dt * (nu + 0.5 * (nu_t[j + 1] + nu_t[j]) / p[P_SIGMA_K]) / geo.dyc[j];
    info = scalar_step(ny, &geo, k, fraction, alpha, k_exp, k_imp, dt, k_wall, -1.0, 0.0, k_new, rows);
    if (info != 0) {
        info += ny;
        goto solved;
    }
    /* eps: the lid value (boundary.surface_dissipation) or zero flux */
    double top_coef = -1.0, eps_top = 0.0;
    if (p[P_DAMPED_SURFACE] != 0.0) {
        eps_top = p[P_C_MU_34] * pow(k[ny - 1], 1.5) / p[P_SURFACE_LENGTH];
        top_coef = dt * fraction[ny - 1] * (nu + nu_t[ny - 1] / p[P_SIGMA_EPS]) / p[P_TOP_HALF_DY];
    }
    eps_wall = np_max(eps_wall, p[P_C_MU_34] * pow(k_wall, 1.5) / p[P_LENGTH_MAX]);
    /* diffusivity at the faces from nu_t interpolated to the face height, times the
     * power-law gradient weight of eps (operators.power_law_gradient_weight) */
    for (Py_ssize_t j = 0; j < ny - 1; j++) {
        double wf = geo.face_weight[j];
        double nu_t_face = (1.0 - wf) * nu_t[j] + wf * nu_t[j + 1];
        double a = eps[j], b = eps[j + 1], ya = geo.heights[j], yb = geo.heights[j + 1];
        double yf = geo.face_heights[j], log_y = geo.log_y[j];
        double n = log(b / a) / log_y;
        double weight;
        if (fabs(n) < 1e-8) {
            weight = (yb - ya) / (yf * log_y);
        } else {
            double linear = (b - a) / (yb - ya);
            double power = n * a * pow(yf / ya, n) / yf;
            weight = power / linear;
        }
        weight = np_min(np_max(weight, 0.2), 5.0);
        alpha[j] = dt * (nu + nu_t_face / p[P_SIGMA_EPS]) / geo.dyc[j] * weight;
    }
    info = scalar_step(ny, &geo, eps, fraction, alpha, e_exp, e_imp, dt, eps_wall, top_coef, eps_top, eps_new, rows);
    if (info != 0) {
        info += 2 * ny;
        goto solved;
    }
    /* the floors */
    for (Py_ssize_t j = 0; j < ny; j++) {
        k_new[j] = np_max(k_new[j], p[P_K_FLOOR]);
        eps_new[j] = np_max(eps_new[j], np_max(p[P_EPS_FLOOR], p[P_C_MU_34] * pow(k_new[j], 1.5) / p[P_LENGTH_MAX]));
    }
solved:
    result = Py_BuildValue("dn", u_star, info);
done:
    PyBuffer_Release(&gb);
    PyBuffer_Release(&pb);
    PyBuffer_Release(&kb);
    PyBuffer_Release(&eb);
    PyBuffer_Release(&ub);
    PyBuffer_Release(&ntb);
    PyBuffer_Release(&cb);
    PyBuffer_Release(&skb);
    PyBuffer_Release(&fb);
    PyBuffer_Release(&kob);
    PyBuffer_Release(&eob);
    PyBuffer_Release(&wb);
    return result;
}

/* momentum_1dv(dt, rho, g_slope, dy, dyc, U, gamma_corner, c_wall, C, F_x, K, U_p, U_new, force_x, work)
 *
 * Step 1 of solver.FlowModel.begin_step on one column (nx = 1): the momentum predictor
 * alpha dU/dt = alpha g sin(theta) + d/dy(alpha Gamma dU/dy) + F/rho + K (U_p - U)/rho with the
 * wall stress and the drag implicit, into U_new, and the force the equation applied,
 * rho (F/rho + K U_p/rho - K/rho U_new), into force_x. Arrays of ny values but dyc and
 * gamma_corner (ny - 1) and work (3 ny). Returns dgtsv's info (0: solved). With one column
 * a cell field averaged to its x-face is the field itself (0.5 (a + a) = a), as numpy has it. */
static PyObject *momentum_1dv(PyObject *self, PyObject *args)
{
    double dt, rho, g_slope, c_wall;
    Py_buffer dyb, dycb, ub, gcb, cb, fxb, kb, upb, unb, fob, wb;
    PyObject *result = NULL;
    if (!PyArg_ParseTuple(args, "dddy*y*y*y*dy*y*y*y*w*w*w*", &dt, &rho, &g_slope, &dyb, &dycb, &ub, &gcb, &c_wall,
                          &cb, &fxb, &kb, &upb, &unb, &fob, &wb))
        return NULL;
    Py_ssize_t ny = dyb.len / 8;
    if (ny < 2 || dycb.len != (ny - 1) * 8 || ub.len != ny * 8 || gcb.len != (ny - 1) * 8 || cb.len != ny * 8
            || fxb.len != ny * 8 || kb.len != ny * 8 || upb.len != ny * 8 || unb.len != ny * 8
            || fob.len != ny * 8 || wb.len < 3 * ny * 8) {
        PyErr_SetString(PyExc_ValueError, "momentum_1dv: buffer sizes do not match the grid");
        goto done;
    }
    const double *dy = dyb.buf, *dyc = dycb.buf, *U = ub.buf, *gc = gcb.buf, *C = cb.buf, *F_x = fxb.buf;
    const double *K = kb.buf, *U_p = upb.buf;
    double *U_new = unb.buf, *force = fob.buf, *w = wb.buf;
    double *lower = w, *diag = w + ny, *upper = w + 2 * ny;
    for (Py_ssize_t j = 0; j < ny; j++) {
        double below = 0.0, above = 0.0, f = 1.0 - C[j];
        if (j > 0)
            below = dt * (0.5 * ((1.0 - C[j]) + (1.0 - C[j - 1]))) * gc[j - 1] / dyc[j - 1];
        if (j < ny - 1)
            above = dt * (0.5 * ((1.0 - C[j + 1]) + (1.0 - C[j]))) * gc[j] / dyc[j];
        lower[j] = -below / dy[j];
        diag[j] = f + (below + above) / dy[j];
        upper[j] = -above / dy[j];
        double drag = K[j] / rho, pull = K[j] * U_p[j] / rho;
        if (j == 0)
            diag[0] += dt * c_wall * f / dy[0];
        diag[j] += dt * drag;
        U_new[j] = f * U[j] + dt * (f * g_slope + F_x[j] / rho + pull);
    }
    Py_ssize_t info = gtsv(ny, lower + 1, diag, upper, U_new);
    if (info == 0) {
        for (Py_ssize_t j = 0; j < ny; j++)
            force[j] = rho * (F_x[j] / rho + K[j] * U_p[j] / rho - K[j] / rho * U_new[j]);
    }
    result = PyLong_FromSsize_t(info);
done:
    PyBuffer_Release(&dyb);
    PyBuffer_Release(&dycb);
    PyBuffer_Release(&ub);
    PyBuffer_Release(&gcb);
    PyBuffer_Release(&cb);
    PyBuffer_Release(&fxb);
    PyBuffer_Release(&kb);
    PyBuffer_Release(&upb);
    PyBuffer_Release(&unb);
    PyBuffer_Release(&fob);
    PyBuffer_Release(&wb);
    return result;
}

/* momentum_terms_1dv(nu, nu_t, U1, u_star, gamma, gamma_corner) -> c_wall
 *
 * solver.FlowModel.momentum_terms on one column: Gamma = nu + nu_t at the cells (ny), its log
 * mean at the interior y-faces (ny - 1) and the wall drag coefficient
 * (boundary.wall_drag_coefficient) of the first cell's velocity U1 and the wall's u*. */
static PyObject *momentum_terms_1dv(PyObject *self, PyObject *args)
{
    double nu, U1, u_star;
    Py_buffer ntb, gb, gcb;
    PyObject *result = NULL;
    if (!PyArg_ParseTuple(args, "dy*ddw*w*", &nu, &ntb, &U1, &u_star, &gb, &gcb))
        return NULL;
    Py_ssize_t ny = ntb.len / 8;
    if (ny < 2 || gb.len != ny * 8 || gcb.len != (ny - 1) * 8) {
        PyErr_SetString(PyExc_ValueError, "momentum_terms_1dv: buffer sizes do not match the grid");
        goto done;
    }
    const double *nu_t = ntb.buf;
    double *gamma = gb.buf, *corner = gcb.buf;
    for (Py_ssize_t j = 0; j < ny; j++)
        gamma[j] = nu + nu_t[j];
    for (Py_ssize_t j = 0; j < ny - 1; j++)
        corner[j] = log_mean(gamma[j], gamma[j + 1]);
    double speed = fabs(U1);
    result = PyFloat_FromDouble(speed > 0.0 ? u_star * u_star / np_max(speed, 1e-300) : 0.0);
done:
    PyBuffer_Release(&ntb);
    PyBuffer_Release(&gb);
    PyBuffer_Release(&gcb);
    return result;
}

/* sources_pass(block, rows, c_row, k_row, max_c) -> bool
 *
 * Whether the source block of state.Sources (rows, cells) passes the checks of
 * Sources._install, in one loop: every value finite, those of row c_row (C) in [0, max_c],
 * those of row k_row (K) >= 0 (False for a block of no cell). */
static PyObject *sources_pass(PyObject *self, PyObject *args)
{
    Py_buffer block;
    Py_ssize_t rows, c_row, k_row;
    double max_c;
    PyObject *result = NULL;
    if (!PyArg_ParseTuple(args, "y*nnnd", &block, &rows, &c_row, &k_row, &max_c))
        return NULL;
    Py_ssize_t size = block.len / 8, cells = rows > 0 ? size / rows : 0;
    if (rows < 1 || cells * rows * 8 != block.len || c_row < 0 || c_row >= rows || k_row < 0 || k_row >= rows) {
        PyErr_SetString(PyExc_ValueError, "sources_pass: the block does not hold the rows named");
        goto done;
    }
    const double *b = block.buf, *C = b + c_row * cells, *K = b + k_row * cells;
    int pass = cells > 0;  /* no cell: numpy's minimum of nothing raises (Sources._install) */
    for (Py_ssize_t q = 0; pass && q < size; q++)
        pass = isfinite(b[q]);
    for (Py_ssize_t q = 0; pass && q < cells; q++)
        pass = C[q] >= 0.0 && C[q] <= max_c && K[q] >= 0.0;
    result = PyBool_FromLong(pass);
done:
    PyBuffer_Release(&block);
    return result;
}

/* state_pass(U, V, k, eps, P) -> bool
 *
 * Whether the fields of a state.FlowState (float64 buffers) pass the checks of
 * FlowState.__post_init__ on their values, in one loop: every value finite, every k and eps
 * > 0 (False for a k or eps of no cell, whose minimum numpy refuses). */
static PyObject *state_pass(PyObject *self, PyObject *args)
{
    Py_buffer b[5];
    PyObject *result = NULL;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*", &b[0], &b[1], &b[2], &b[3], &b[4]))
        return NULL;
    int pass = b[2].len > 0 && b[3].len > 0;
    for (int f = 0; pass && f < 5; f++) {
        const double *a = b[f].buf;
        Py_ssize_t n = b[f].len / 8;
        if (n * 8 != b[f].len) {
            PyErr_SetString(PyExc_ValueError, "state_pass: a field is not a float64 buffer");
            goto done;
        }
        for (Py_ssize_t q = 0; pass && q < n; q++)
            pass = (f == 2 || f == 3) ? (isfinite(a[q]) && a[q] > 0.0) : isfinite(a[q]);
    }
    result = PyBool_FromLong(pass);
done:
    for (int f = 0; f < 5; f++)
        PyBuffer_Release(&b[f]);
    return result;
}

static PyMethodDef methods[] = {
    {"complete_1dv", complete_1dv, METH_VARARGS, "solver.FlowModel._complete_step on one column (nx = 1)"},
    {"momentum_1dv", momentum_1dv, METH_VARARGS, "step 1 of solver.FlowModel.begin_step on one column (nx = 1)"},
    {"momentum_terms_1dv", momentum_terms_1dv, METH_VARARGS, "solver.FlowModel.momentum_terms on one column"},
    {"sources_pass", sources_pass, METH_VARARGS, "the checks of state.Sources._install"},
    {"state_pass", state_pass, METH_VARARGS, "the checks of state.FlowState on its values"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_native", "Compiled loop of the 1DV fluid step (cfd.native).", -1, methods,
};

PyMODINIT_FUNC PyInit__native(void)
{
    return PyModule_Create(&module);
}
