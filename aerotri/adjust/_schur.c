/* The compiled kernel of the Schur engine (aerotri/adjust/engine.py).
 *
 * Two loops over observations that numpy runs as a dozen batched passes:
 *
 *   evaluate: the whitened collinearity residual of every observation (photo frame,
 *     x = -f v_x / v_z, y = -f v_y / v_z, v = R^T (X - C); gtsam's cheirality rule: an
 *     observation with v_z >= 0 has residual 2 f / sigma in both components and zero
 *     Jacobians), the robust kernel's loss and IRLS weight (gtsam's block reweighting of
 *     the 2-vector), and with jacobians the weighted Jacobians (rotation: right
 *     perturbation about the photo axes, dv = [v]x dtheta; centre: -d/dX) accumulated
 *     into the normal-equation blocks U (6x6 a photo), V (3x3 a point), W (6x3 an
 *     observation) and the gradients gc, gx;
 *   reduce: Y = W V^-1 per observation, and -sum Y_a W_b^T over the pairs (a, b) of
 *     observations of one point into the 6x6 blocks of the reduced camera system.
 *
 * The formulas are those of the numpy path in engine.py (tests/adjust/test_engine.py
 * holds the two together).  Buffers come through the buffer protocol, C-contiguous,
 * float64 or int64; the Python side checks shapes.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

typedef struct {
    Py_buffer b;
    int held;
} buf_t;

static int get(PyObject *o, buf_t *bf, Py_ssize_t count, Py_ssize_t size, int writable,
               const char *name)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(o, &bf->b, flags) < 0) return -1;
    bf->held = 1;
    if (bf->b.itemsize != size || bf->b.len != count * size) {
        PyErr_Format(PyExc_ValueError, "_schur: buffer %s has %zd bytes, expected %zd", name,
                     bf->b.len, count * size);
        return -1;
    }
    return 0;
}

/* kernel: 0 none, 1 huber, 2 cauchy */
static inline void robust(int kernel, double k, double e, double *w, double *loss)
{
    if (kernel == 1) {
        if (e <= k) {
            *w = 1.0;
            *loss = 0.5 * e * e;
        } else {
            *w = k / e;
            *loss = k * e - 0.5 * k * k;
        }
    } else if (kernel == 2) {
        *w = k * k / (k * k + e * e);
        *loss = 0.5 * k * k * log1p(e * e / (k * k));
    } else {
        *w = 1.0;
        *loss = 0.5 * e * e;
    }
}

/* evaluate(m, jacobians, kernel, k, op, oq, xy, f, s, R, C, X,
 *          r, Jp, Jx, U, V, W, gc, gx) -> (loss, error0)
 * m observations; f, s per observation; R (n_ph, 9) row-major photo-to-ground, C (n_ph, 3),
 * X (n_pt, 3).  Outputs (only with jacobians): r (m, 2), Jp (m, 12), Jx (m, 6), W (m, 18)
 * written; U (n_ph, 36), V (n_pt, 9), gc (n_ph, 6), gx (n_pt, 3) accumulated. */
static PyObject *py_evaluate(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 20) {
        PyErr_Format(PyExc_TypeError, "_schur.evaluate takes 20 arguments, got %zd", nargs);
        return NULL;
    }
    Py_ssize_t m = PyLong_AsSsize_t(args[0]);
    int jac = (int)PyLong_AsLong(args[1]);
    int kernel = (int)PyLong_AsLong(args[2]);
    double kk = PyFloat_AsDouble(args[3]);
    if (PyErr_Occurred()) return NULL;
    buf_t bf[16];
    memset(bf, 0, sizeof(bf));
    PyObject *ret = NULL;
    /* sizes of R, C, X, U, V, gc, gx are checked as multiples only */
    if (get(args[4], &bf[0], m, 8, 0, "op") < 0 || get(args[5], &bf[1], m, 8, 0, "oq") < 0 ||
        get(args[6], &bf[2], 2 * m, 8, 0, "xy") < 0 || get(args[7], &bf[3], m, 8, 0, "f") < 0 ||
        get(args[8], &bf[4], m, 8, 0, "s") < 0)
        goto done;
    for (int i = 0; i < 3; i++) {
        if (PyObject_GetBuffer(args[9 + i], &bf[5 + i].b, PyBUF_C_CONTIGUOUS) < 0) goto done;
        bf[5 + i].held = 1;
    }
    Py_ssize_t n_ph = bf[5].b.len / (9 * 8), n_pt = bf[7].b.len / (3 * 8);
    if (bf[6].b.len != n_ph * 3 * 8) {
        PyErr_SetString(PyExc_ValueError, "_schur.evaluate: R and C disagree");
        goto done;
    }
    if (jac) {
        if (get(args[12], &bf[8], 2 * m, 8, 1, "r") < 0 ||
            get(args[13], &bf[9], 12 * m, 8, 1, "Jp") < 0 ||
            get(args[14], &bf[10], 6 * m, 8, 1, "Jx") < 0 ||
            get(args[15], &bf[11], 36 * n_ph, 8, 1, "U") < 0 ||
            get(args[16], &bf[12], 9 * n_pt, 8, 1, "V") < 0 ||
            get(args[17], &bf[13], 18 * m, 8, 1, "W") < 0 ||
            get(args[18], &bf[14], 6 * n_ph, 8, 1, "gc") < 0 ||
            get(args[19], &bf[15], 3 * n_pt, 8, 1, "gx") < 0)
            goto done;
    }
    const int64_t *op = bf[0].b.buf, *oq = bf[1].b.buf;
    const double *xy = bf[2].b.buf, *fv = bf[3].b.buf, *sv = bf[4].b.buf;
    const double *R = bf[5].b.buf, *C = bf[6].b.buf, *X = bf[7].b.buf;
    double *r = jac ? bf[8].b.buf : NULL, *Jp = jac ? bf[9].b.buf : NULL;
    double *Jx = jac ? bf[10].b.buf : NULL, *U = jac ? bf[11].b.buf : NULL;
    double *V = jac ? bf[12].b.buf : NULL, *W = jac ? bf[13].b.buf : NULL;
    double *gc = jac ? bf[14].b.buf : NULL, *gx = jac ? bf[15].b.buf : NULL;
    double loss_sum = 0.0, err0 = 0.0;
    int bad = 0;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t n = 0; n < m; n++) {
        int64_t a = op[n], q = oq[n];
        if (a < 0 || a >= n_ph || q < 0 || q >= n_pt) {
            bad = 1;
            break;
        }
        const double *Ra = R + 9 * a;
        double d[3] = {X[3 * q] - C[3 * a], X[3 * q + 1] - C[3 * a + 1],
                       X[3 * q + 2] - C[3 * a + 2]};
        double v[3];
        for (int k = 0; k < 3; k++) v[k] = Ra[k] * d[0] + Ra[3 + k] * d[1] + Ra[6 + k] * d[2];
        double f = fv[n], s = sv[n], z = v[2];
        double rr[2], jv[2][3] = {{0, 0, 0}, {0, 0, 0}};
        int behind = !(z < 0.0);
        if (behind) {
            rr[0] = rr[1] = 2.0 * f / s;
        } else {
            rr[0] = (-f * v[0] / z - xy[2 * n]) / s;
            rr[1] = (-f * v[1] / z - xy[2 * n + 1]) / s;
            double g = f / s;
            jv[0][0] = jv[1][1] = -g / z;
            jv[0][2] = g * v[0] / (z * z);
            jv[1][2] = g * v[1] / (z * z);
        }
        double e = sqrt(rr[0] * rr[0] + rr[1] * rr[1]), w, loss;
        robust(kernel, kk, e, &w, &loss);
        loss_sum += loss;
        if (!jac) continue;
        double sw = sqrt(w);
        rr[0] *= sw;
        rr[1] *= sw;
        err0 += 0.5 * (rr[0] * rr[0] + rr[1] * rr[1]);
        /* point: Jx = Jv R^T; pose: [Jv [v]x, -Jx] */
        double jx[2][3], jp[2][6];
        double sk[3][3] = {{0, -v[2], v[1]}, {v[2], 0, -v[0]}, {-v[1], v[0], 0}};
        for (int i = 0; i < 2; i++) {
            for (int c = 0; c < 3; c++) {
                jx[i][c] = sw * (jv[i][0] * Ra[3 * c] + jv[i][1] * Ra[3 * c + 1] +
                                 jv[i][2] * Ra[3 * c + 2]);
                jp[i][c] = sw * (jv[i][0] * sk[0][c] + jv[i][1] * sk[1][c] +
                                 jv[i][2] * sk[2][c]);
                jp[i][3 + c] = -jx[i][c];
            }
        }
        r[2 * n] = rr[0];
        r[2 * n + 1] = rr[1];
        double *Jpn = Jp + 12 * n, *Jxn = Jx + 6 * n, *Wn = W + 18 * n;
        for (int i = 0; i < 2; i++) {
            for (int c = 0; c < 6; c++) Jpn[6 * i + c] = jp[i][c];
            for (int c = 0; c < 3; c++) Jxn[3 * i + c] = jx[i][c];
        }
        double *Ua = U + 36 * a, *Vq = V + 9 * q, *ga = gc + 6 * a, *gq = gx + 3 * q;
        for (int i = 0; i < 6; i++) {
            for (int j = 0; j < 6; j++) Ua[6 * i + j] += jp[0][i] * jp[0][j] + jp[1][i] * jp[1][j];
            for (int j = 0; j < 3; j++) Wn[3 * i + j] = jp[0][i] * jx[0][j] + jp[1][i] * jx[1][j];
            ga[i] += jp[0][i] * rr[0] + jp[1][i] * rr[1];
        }
        for (int i = 0; i < 3; i++) {
            for (int j = 0; j < 3; j++) Vq[3 * i + j] += jx[0][i] * jx[0][j] + jx[1][i] * jx[1][j];
            gq[i] += jx[0][i] * rr[0] + jx[1][i] * rr[1];
        }
    }
    Py_END_ALLOW_THREADS
    if (bad) {
        PyErr_SetString(PyExc_IndexError, "_schur.evaluate: photo or point index out of range");
        goto done;
    }
    ret = Py_BuildValue("(dd)", loss_sum, err0);
done:
    for (int i = 0; i < 16; i++)
        if (bf[i].held) PyBuffer_Release(&bf[i].b);
    return ret;
}

/* reduce(m, n_pairs, n_blocks, oq, W, Vinv, pa, pb, pblock, Y, blocks)
 * Y (m, 18) = W V^-1 written; blocks (n_blocks, 36) -= Y_a W_b^T over the pairs. */
static PyObject *py_reduce(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 11) {
        PyErr_Format(PyExc_TypeError, "_schur.reduce takes 11 arguments, got %zd", nargs);
        return NULL;
    }
    Py_ssize_t m = PyLong_AsSsize_t(args[0]), np_ = PyLong_AsSsize_t(args[1]);
    Py_ssize_t nb = PyLong_AsSsize_t(args[2]);
    if (PyErr_Occurred()) return NULL;
    buf_t bf[8];
    memset(bf, 0, sizeof(bf));
    PyObject *ret = NULL;
    if (get(args[3], &bf[0], m, 8, 0, "oq") < 0 || get(args[4], &bf[1], 18 * m, 8, 0, "W") < 0)
        goto done;
    if (PyObject_GetBuffer(args[5], &bf[2].b, PyBUF_C_CONTIGUOUS) < 0) goto done;
    bf[2].held = 1;
    if (get(args[6], &bf[3], np_, 8, 0, "pa") < 0 || get(args[7], &bf[4], np_, 8, 0, "pb") < 0 ||
        get(args[8], &bf[5], np_, 8, 0, "pblock") < 0 ||
        get(args[9], &bf[6], 18 * m, 8, 1, "Y") < 0 ||
        get(args[10], &bf[7], 36 * nb, 8, 1, "blocks") < 0)
        goto done;
    Py_ssize_t n_pt = bf[2].b.len / (9 * 8);
    const int64_t *oq = bf[0].b.buf, *pa = bf[3].b.buf, *pb = bf[4].b.buf;
    const int64_t *pblk = bf[5].b.buf;
    const double *W = bf[1].b.buf, *Vi = bf[2].b.buf;
    double *Y = bf[6].b.buf, *B = bf[7].b.buf;
    int bad = 0;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t n = 0; n < m; n++) {
        int64_t q = oq[n];
        if (q < 0 || q >= n_pt) {
            bad = 1;
            break;
        }
        const double *Wn = W + 18 * n, *Vq = Vi + 9 * q;
        double *Yn = Y + 18 * n;
        for (int i = 0; i < 6; i++)
            for (int j = 0; j < 3; j++)
                Yn[3 * i + j] = Wn[3 * i] * Vq[j] + Wn[3 * i + 1] * Vq[3 + j] +
                                Wn[3 * i + 2] * Vq[6 + j];
    }
    for (Py_ssize_t p = 0; p < np_ && !bad; p++) {
        int64_t a = pa[p], b = pb[p], t = pblk[p];
        if (a < 0 || a >= m || b < 0 || b >= m || t < 0 || t >= nb) {
            bad = 1;
            break;
        }
        const double *Ya = Y + 18 * a, *Wb = W + 18 * b;
        double *Bt = B + 36 * t;
        for (int i = 0; i < 6; i++)
            for (int j = 0; j < 6; j++)
                Bt[6 * i + j] -= Ya[3 * i] * Wb[3 * j] + Ya[3 * i + 1] * Wb[3 * j + 1] +
                                 Ya[3 * i + 2] * Wb[3 * j + 2];
    }
    Py_END_ALLOW_THREADS
    if (bad) {
        PyErr_SetString(PyExc_IndexError, "_schur.reduce: index out of range");
        goto done;
    }
    ret = Py_None;
    Py_INCREF(ret);
done:
    for (int i = 0; i < 8; i++)
        if (bf[i].held) PyBuffer_Release(&bf[i].b);
    return ret;
}

/* invert3(n, V, lam, Vinv) -> number of points whose V + lam I is not positive definite
 * (their rows of Vinv are left NaN for the caller to fill). */
static PyObject *py_invert3(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 4) {
        PyErr_Format(PyExc_TypeError, "_schur.invert3 takes 4 arguments, got %zd", nargs);
        return NULL;
    }
    Py_ssize_t n = PyLong_AsSsize_t(args[0]);
    double lam = PyFloat_AsDouble(args[2]);
    if (PyErr_Occurred()) return NULL;
    buf_t bf[2];
    memset(bf, 0, sizeof(bf));
    PyObject *ret = NULL;
    if (get(args[1], &bf[0], 9 * n, 8, 0, "V") < 0 || get(args[3], &bf[1], 9 * n, 8, 1, "Vinv") < 0)
        goto done;
    const double *V = bf[0].b.buf;
    double *O = bf[1].b.buf;
    Py_ssize_t bad = 0;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t q = 0; q < n; q++) {
        const double *A = V + 9 * q;
        double a = A[0] + lam, b = A[1], c = A[2], d = A[3], e = A[4] + lam, f = A[5];
        double g = A[6], h = A[7], k = A[8] + lam;
        double c00 = e * k - f * h, c01 = c * h - b * k, c02 = b * f - c * e;
        double det = a * c00 + d * c01 + g * c02;
        double *o = O + 9 * q;
        /* positive definite: the leading minors a, a e - b d and det all positive */
        if (!(a > 0.0) || !(a * e - b * d > 0.0) || !(det > 0.0) || !isfinite(det)) {
            for (int i = 0; i < 9; i++) o[i] = NAN;
            bad++;
            continue;
        }
        double r = 1.0 / det;
        o[0] = c00 * r;
        o[1] = c01 * r;
        o[2] = c02 * r;
        o[3] = (f * g - d * k) * r;
        o[4] = (a * k - c * g) * r;
        o[5] = (c * d - a * f) * r;
        o[6] = (d * h - e * g) * r;
        o[7] = (b * g - a * h) * r;
        o[8] = (a * e - b * d) * r;
    }
    Py_END_ALLOW_THREADS
    ret = PyLong_FromSsize_t(bad);
done:
    for (int i = 0; i < 2; i++)
        if (bf[i].held) PyBuffer_Release(&bf[i].b);
    return ret;
}

/* gather(mode, m, op, oq, M, x, out)
 * mode 0: out[op[n]] (6) += M_n (6x3) x[oq[n]] (3)   -- the reduced right-hand side, M = Y
 * mode 1: out[oq[n]] (3) += M_n^T (3x6) x[op[n]] (6) -- the back-substitution, M = W */
static PyObject *py_gather(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 7) {
        PyErr_Format(PyExc_TypeError, "_schur.gather takes 7 arguments, got %zd", nargs);
        return NULL;
    }
    int mode = (int)PyLong_AsLong(args[0]);
    Py_ssize_t m = PyLong_AsSsize_t(args[1]);
    if (PyErr_Occurred()) return NULL;
    buf_t bf[5];
    memset(bf, 0, sizeof(bf));
    PyObject *ret = NULL;
    if (get(args[2], &bf[0], m, 8, 0, "op") < 0 || get(args[3], &bf[1], m, 8, 0, "oq") < 0 ||
        get(args[4], &bf[2], 18 * m, 8, 0, "M") < 0)
        goto done;
    if (PyObject_GetBuffer(args[5], &bf[3].b, PyBUF_C_CONTIGUOUS) < 0) goto done;
    bf[3].held = 1;
    if (PyObject_GetBuffer(args[6], &bf[4].b, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0)
        goto done;
    bf[4].held = 1;
    const int64_t *op = bf[0].b.buf, *oq = bf[1].b.buf;
    const double *M = bf[2].b.buf, *x = bf[3].b.buf;
    double *out = bf[4].b.buf;
    Py_ssize_t nx = bf[3].b.len / 8, no = bf[4].b.len / 8;
    int bad = 0;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t n = 0; n < m; n++) {
        const double *Mn = M + 18 * n;
        int64_t a = op[n], q = oq[n];
        if (mode == 0) {
            if (3 * q + 3 > nx || 6 * a + 6 > no || a < 0 || q < 0) { bad = 1; break; }
            const double *xq = x + 3 * q;
            double *o = out + 6 * a;
            for (int i = 0; i < 6; i++)
                o[i] += Mn[3 * i] * xq[0] + Mn[3 * i + 1] * xq[1] + Mn[3 * i + 2] * xq[2];
        } else {
            if (6 * a + 6 > nx || 3 * q + 3 > no || a < 0 || q < 0) { bad = 1; break; }
            const double *xa = x + 6 * a;
            double *o = out + 3 * q;
            for (int j = 0; j < 3; j++) {
                double t = 0.0;
                for (int i = 0; i < 6; i++) t += Mn[3 * i + j] * xa[i];
                o[j] += t;
            }
        }
    }
    Py_END_ALLOW_THREADS
    if (bad) {
        PyErr_SetString(PyExc_IndexError, "_schur.gather: index out of range");
        goto done;
    }
    ret = Py_None;
    Py_INCREF(ret);
done:
    for (int i = 0; i < 5; i++)
        if (bf[i].held) PyBuffer_Release(&bf[i].b);
    return ret;
}

/* 6x6 dense helpers (row-major) */
static int chol6(double *A) /* lower Cholesky in place (upper part left); 0 ok */
{
    for (int j = 0; j < 6; j++) {
        double d = A[6 * j + j];
        for (int k = 0; k < j; k++) d -= A[6 * j + k] * A[6 * j + k];
        if (!(d > 0.0) || !isfinite(d)) return -1;
        d = sqrt(d);
        A[6 * j + j] = d;
        for (int i = j + 1; i < 6; i++) {
            double t = A[6 * i + j];
            for (int k = 0; k < j; k++) t -= A[6 * i + k] * A[6 * j + k];
            A[6 * i + j] = t / d;
        }
    }
    for (int i = 0; i < 6; i++)
        for (int j = i + 1; j < 6; j++) A[6 * i + j] = 0.0;
    return 0;
}

/* B := B Lkk^-T (B 6x6, Lkk lower): solve X Lkk^T = B row by row */
static void trsm_rt(const double *L, double *B)
{
    for (int r = 0; r < 6; r++) {
        double *b = B + 6 * r;
        for (int j = 0; j < 6; j++) {
            double t = b[j];
            for (int k = 0; k < j; k++) t -= b[k] * L[6 * j + k];
            b[j] = t / L[6 * j + j];
        }
    }
}

/* block_cholesky(n, colptr, L, upd_ptr, upd_i, upd_l, upd_t) -> 0 ok, else 1 + column
 * L (nnz_blocks, 36): the lower block pattern by column (the diagonal block first), holding
 * the matrix on entry and its Cholesky factor on return.  Column k's updates: for u in
 * upd_ptr[k]..upd_ptr[k+1]: L[upd_t] -= L[upd_i] L[upd_l]^T (positions of blocks). */
static PyObject *py_block_cholesky(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 7) {
        PyErr_Format(PyExc_TypeError, "_schur.block_cholesky takes 7 arguments, got %zd",
                     nargs);
        return NULL;
    }
    Py_ssize_t n = PyLong_AsSsize_t(args[0]);
    if (PyErr_Occurred()) return NULL;
    buf_t bf[6];
    memset(bf, 0, sizeof(bf));
    PyObject *ret = NULL;
    if (get(args[1], &bf[0], n + 1, 8, 0, "colptr") < 0) goto done;
    const int64_t *cp = bf[0].b.buf;
    if (get(args[2], &bf[1], 36 * cp[n], 8, 1, "L") < 0 ||
        get(args[3], &bf[2], n + 1, 8, 0, "upd_ptr") < 0)
        goto done;
    const int64_t *up = bf[2].b.buf;
    Py_ssize_t nu = up[n];
    if (get(args[4], &bf[3], nu, 8, 0, "upd_i") < 0 || get(args[5], &bf[4], nu, 8, 0, "upd_l") < 0 ||
        get(args[6], &bf[5], nu, 8, 0, "upd_t") < 0)
        goto done;
    double *L = bf[1].b.buf;
    const int64_t *ui = bf[3].b.buf, *ul = bf[4].b.buf, *ut = bf[5].b.buf;
    Py_ssize_t fail = 0;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t k = 0; k < n && !fail; k++) {
        double *D = L + 36 * cp[k];
        if (chol6(D) != 0) {
            fail = k + 1;
            break;
        }
        for (int64_t p = cp[k] + 1; p < cp[k + 1]; p++) trsm_rt(D, L + 36 * p);
        for (int64_t u = up[k]; u < up[k + 1]; u++) {
            const double *A = L + 36 * ui[u], *B = L + 36 * ul[u];
            double *T = L + 36 * ut[u];
            double Bt[36];   /* B^T, so that the innermost loop runs along rows */
            for (int j = 0; j < 6; j++)
                for (int q = 0; q < 6; q++) Bt[6 * q + j] = B[6 * j + q];
            for (int i = 0; i < 6; i++) {
                double acc[6] = {0, 0, 0, 0, 0, 0};
                for (int q = 0; q < 6; q++) {
                    double a = A[6 * i + q];
                    for (int j = 0; j < 6; j++) acc[j] += a * Bt[6 * q + j];
                }
                for (int j = 0; j < 6; j++) T[6 * i + j] -= acc[j];
            }
        }
    }
    Py_END_ALLOW_THREADS
    ret = PyLong_FromSsize_t(fail);
done:
    for (int i = 0; i < 6; i++)
        if (bf[i].held) PyBuffer_Release(&bf[i].b);
    return ret;
}

/* block_solve(n, colptr, rowidx, L, x): x (n, 6) := (L L^T)^-1 x in place */
static PyObject *py_block_solve(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 5) {
        PyErr_Format(PyExc_TypeError, "_schur.block_solve takes 5 arguments, got %zd", nargs);
        return NULL;
    }
    Py_ssize_t n = PyLong_AsSsize_t(args[0]);
    if (PyErr_Occurred()) return NULL;
    buf_t bf[4];
    memset(bf, 0, sizeof(bf));
    PyObject *ret = NULL;
    if (get(args[1], &bf[0], n + 1, 8, 0, "colptr") < 0) goto done;
    const int64_t *cp = bf[0].b.buf;
    if (get(args[2], &bf[1], cp[n], 8, 0, "rowidx") < 0 ||
        get(args[3], &bf[2], 36 * cp[n], 8, 0, "L") < 0 ||
        get(args[4], &bf[3], 6 * n, 8, 1, "x") < 0)
        goto done;
    const int64_t *ri = bf[1].b.buf;
    const double *L = bf[2].b.buf;
    double *x = bf[3].b.buf;
    Py_BEGIN_ALLOW_THREADS
    /* forward: L y = b */
    for (Py_ssize_t k = 0; k < n; k++) {
        const double *D = L + 36 * cp[k];
        double *xk = x + 6 * k;
        for (int j = 0; j < 6; j++) {
            double t = xk[j];
            for (int q = 0; q < j; q++) t -= D[6 * j + q] * xk[q];
            xk[j] = t / D[6 * j + j];
        }
        for (int64_t p = cp[k] + 1; p < cp[k + 1]; p++) {
            const double *A = L + 36 * p;
            double *xi = x + 6 * ri[p];
            for (int i = 0; i < 6; i++) {
                double t = 0.0;
                for (int q = 0; q < 6; q++) t += A[6 * i + q] * xk[q];
                xi[i] -= t;
            }
        }
    }
    /* backward: L^T x = y */
    for (Py_ssize_t k = n - 1; k >= 0; k--) {
        const double *D = L + 36 * cp[k];
        double *xk = x + 6 * k;
        for (int64_t p = cp[k] + 1; p < cp[k + 1]; p++) {
            const double *A = L + 36 * p, *xi = x + 6 * ri[p];
            for (int q = 0; q < 6; q++) {
                double t = 0.0;
                for (int i = 0; i < 6; i++) t += A[6 * i + q] * xi[i];
                xk[q] -= t;
            }
        }
        for (int j = 5; j >= 0; j--) {
            double t = xk[j];
            for (int q = j + 1; q < 6; q++) t -= D[6 * q + j] * xk[q];
            xk[j] = t / D[6 * j + j];
        }
    }
    Py_END_ALLOW_THREADS
    ret = Py_None;
    Py_INCREF(ret);
done:
    for (int i = 0; i < 4; i++)
        if (bf[i].held) PyBuffer_Release(&bf[i].b);
    return ret;
}

/* the inverse of a lower triangular 6x6 (row-major), lower */
static void inv_lower6(const double *D, double *O)
{
    memset(O, 0, 36 * sizeof(double));
    for (int j = 0; j < 6; j++) {
        O[6 * j + j] = 1.0 / D[6 * j + j];
        for (int i = j + 1; i < 6; i++) {
            double t = 0.0;
            for (int q = j; q < i; q++) t += D[6 * i + q] * O[6 * q + j];
            O[6 * i + j] = -t / D[6 * i + i];
        }
    }
}

/* takahashi(n, colptr, L, upd_ptr, upd_i, upd_l, upd_t, Z) -> 0 or -1 (no memory)
 * Z (nnz, 36): the blocks of S^-1 = (L L^T)^-1 on the pattern of L (selected inversion,
 * Takahashi's recurrences from the last column):
 *   Z_ik = -sum_l Z_il G_lk (i, l in the pattern of column k), G_lk = L_lk L_kk^-1,
 *   Z_kk = L_kk^-T L_kk^-1 - sum_l Z_lk^T G_lk. */
static PyObject *py_takahashi(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 8) {
        PyErr_Format(PyExc_TypeError, "_schur.takahashi takes 8 arguments, got %zd", nargs);
        return NULL;
    }
    Py_ssize_t n = PyLong_AsSsize_t(args[0]);
    if (PyErr_Occurred()) return NULL;
    buf_t bf[7];
    memset(bf, 0, sizeof(bf));
    PyObject *ret = NULL;
    double *G = NULL;
    if (get(args[1], &bf[0], n + 1, 8, 0, "colptr") < 0) goto done;
    const int64_t *cp = bf[0].b.buf;
    if (get(args[2], &bf[1], 36 * cp[n], 8, 0, "L") < 0 ||
        get(args[3], &bf[2], n + 1, 8, 0, "upd_ptr") < 0)
        goto done;
    const int64_t *up = bf[2].b.buf;
    Py_ssize_t nu = up[n];
    if (get(args[4], &bf[3], nu, 8, 0, "upd_i") < 0 || get(args[5], &bf[4], nu, 8, 0, "upd_l") < 0 ||
        get(args[6], &bf[5], nu, 8, 0, "upd_t") < 0 ||
        get(args[7], &bf[6], 36 * cp[n], 8, 1, "Z") < 0)
        goto done;
    const double *L = bf[1].b.buf;
    const int64_t *ui = bf[3].b.buf, *ul = bf[4].b.buf, *ut = bf[5].b.buf;
    double *Z = bf[6].b.buf;
    Py_ssize_t cmax = 1;
    for (Py_ssize_t k = 0; k < n; k++)
        if (cp[k + 1] - cp[k] > cmax) cmax = cp[k + 1] - cp[k];
    G = malloc(sizeof(double) * 36 * cmax * 2);
    if (!G) {
        PyErr_NoMemory();
        goto done;
    }
    Py_BEGIN_ALLOW_THREADS
    double Dinv[36];
    for (Py_ssize_t k = n - 1; k >= 0; k--) {
        int64_t base = cp[k] + 1, c = cp[k + 1] - base;
        inv_lower6(L + 36 * cp[k], Dinv);
        double *Gk = G, *Zk = G + 36 * cmax;
        for (int64_t a = 0; a < c; a++) {
            const double *La = L + 36 * (base + a);
            double *g = Gk + 36 * a;
            for (int i = 0; i < 6; i++)
                for (int j = 0; j < 6; j++) {
                    double t = 0.0;
                    for (int q = j; q < 6; q++) t += La[6 * i + q] * Dinv[6 * q + j];
                    g[6 * i + j] = t;
                }
        }
        memset(Zk, 0, sizeof(double) * 36 * c);
        for (int64_t u = up[k]; u < up[k + 1]; u++) {
            int64_t a = ui[u] - base, b = ul[u] - base;
            const double *T = Z + 36 * ut[u], *ga = Gk + 36 * a, *gb = Gk + 36 * b;
            double *za = Zk + 36 * a, *zb = Zk + 36 * b;
            for (int i = 0; i < 6; i++)
                for (int j = 0; j < 6; j++) {
                    double t = 0.0;
                    for (int q = 0; q < 6; q++) t += T[6 * i + q] * gb[6 * q + j];
                    za[6 * i + j] -= t;
                }
            if (a != b)
                for (int i = 0; i < 6; i++)
                    for (int j = 0; j < 6; j++) {
                        double t = 0.0;
                        for (int q = 0; q < 6; q++) t += T[6 * q + i] * ga[6 * q + j];
                        zb[6 * i + j] -= t;
                    }
        }
        double *Zkk = Z + 36 * cp[k];
        for (int i = 0; i < 6; i++)
            for (int j = 0; j < 6; j++) {
                double t = 0.0;
                for (int q = 0; q < 6; q++) t += Dinv[6 * q + i] * Dinv[6 * q + j];
                for (int64_t a = 0; a < c; a++) {
                    const double *za = Zk + 36 * a, *ga = Gk + 36 * a;
                    for (int q = 0; q < 6; q++) t -= za[6 * q + i] * ga[6 * q + j];
                }
                Zkk[6 * i + j] = t;
            }
        memcpy(Z + 36 * base, Zk, sizeof(double) * 36 * c);
    }
    Py_END_ALLOW_THREADS
    ret = Py_None;
    Py_INCREF(ret);
done:
    free(G);
    for (int i = 0; i < 7; i++)
        if (bf[i].held) PyBuffer_Release(&bf[i].b);
    return ret;
}

static PyMethodDef methods[] = {
    {"takahashi", (PyCFunction)(void (*)(void))py_takahashi, METH_FASTCALL,
     "takahashi(n, colptr, L, upd_ptr, upd_i, upd_l, upd_t, Z)\n\nThe blocks of (L L^T)^-1 "
     "on the pattern of L (selected inversion)."},
    {"block_cholesky", (PyCFunction)(void (*)(void))py_block_cholesky, METH_FASTCALL,
     "block_cholesky(n, colptr, L, upd_ptr, upd_i, upd_l, upd_t) -> 0 or 1 + failed column"
     "\n\nNumeric Cholesky of a 6x6-block sparse matrix in its symbolic pattern."},
    {"block_solve", (PyCFunction)(void (*)(void))py_block_solve, METH_FASTCALL,
     "block_solve(n, colptr, rowidx, L, x)\n\nx := (L L^T)^-1 x, x (n, 6)."},
    {"invert3", (PyCFunction)(void (*)(void))py_invert3, METH_FASTCALL,
     "invert3(n, V, lam, Vinv) -> count\n\nInverses of V + lam I (n, 3, 3); rows of the "
     "count not positive definite are NaN."},
    {"gather", (PyCFunction)(void (*)(void))py_gather, METH_FASTCALL,
     "gather(mode, m, op, oq, M, x, out)\n\nmode 0: out[op] += M x[oq]; mode 1: out[oq] += "
     "M^T x[op] (M (m, 6, 3))."},
    {"evaluate", (PyCFunction)(void (*)(void))py_evaluate, METH_FASTCALL,
     "evaluate(m, jacobians, kernel, k, op, oq, xy, f, s, R, C, X, r, Jp, Jx, U, V, W, gc, "
     "gx) -> (loss, error0)\n\nResiduals, loss and (with jacobians) the normal-equation "
     "blocks of m observations; see aerotri/adjust/engine.py."},
    {"reduce", (PyCFunction)(void (*)(void))py_reduce, METH_FASTCALL,
     "reduce(m, n_pairs, n_blocks, oq, W, Vinv, pa, pb, pblock, Y, blocks)\n\nY = W V^-1 and "
     "blocks -= Y_a W_b^T over the observation pairs; see aerotri/adjust/engine.py."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_schur",
                                    "Compiled kernel of the Schur bundle engine.", -1, methods};

PyMODINIT_FUNC PyInit__schur(void) { return PyModule_Create(&module); }
