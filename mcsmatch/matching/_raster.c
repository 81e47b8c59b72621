/*
 * mcsmatch.matching._raster: raster look-ups of many poses' points in one pass (issue 11,
 * the p95 time per localisation query; used by mcsmatch/matching/single.py).
 *
 * The `single` matcher judges up to 2000 pose hypotheses against a global map through
 * rasters (single._Grid): each query point is moved by each pose and the raster cell it falls
 * in is read. In numpy that is a dozen array passes with (H, K) temporaries; here it is one
 * loop. The arithmetic is the numpy code's, operation by operation, in IEEE double (no
 * -ffast-math, no contraction into fused multiply-adds: ISO C99 mode), so the cells are the
 * same ones (tests/test_single_speed.py compares both):
 *
 *     x  = c * px - s * py + tx          y  = s * px + c * py + ty
 *     cx = floor((x - lo0) / res + 0.5)  cy = floor((y - lo1) / res + 0.5)
 *     cell = clip(cx + 1, 0, n0 + 1) * (n1 + 2) + clip(cy + 1, 0, n1 + 1)
 *
 * (a raster padded by one cell on every side; points outside land in the pad). c and s are
 * the cosines and sines numpy computed, passed in, so that no libm difference can enter.
 *
 * Functions (all arrays C-contiguous; the caller allocates the outputs):
 *   cells(pts, poses, cs, sn, lo0, lo1, res, n0, n1, out_int64)     -> None
 *   count(pts, poses, cs, sn, lo0, lo1, res, n0, n1, mask_u8, out_int64) -> None
 *       out[h] = number of points k whose cell is nonzero in mask
 *   gather_f32(pts, poses, cs, sn, lo0, lo1, res, n0, n1, values_f32, out_f32) -> None
 *       out[h, k] = values[cell]
 *   icp_sums(pts, poses, cs, sn, lo0, lo1, res, n0, n1, dist_f32, near_i32, map_x, map_y,
 *            gate_f32, out_f64) -> None
 *       one round of point-to-point ICP per pose (mcsmatch.localisation.GlobalMap.refine_many):
 *       the readings k whose cell's distance (float32) is below gate (float32) and whose
 *       nearest map reading j = near[cell] is >= 0 are paired with map reading j; out[h] =
 *       (wsum, pcx, pcy, qcx, qcy, dot, cross): their count, the centroids of the paired map
 *       and query readings, and the sums of w * (dq . dp) and w * (dq x dp) about them. Every
 *       sum runs over all K readings in order, sequentially (w = 0 for the unpaired: the
 *       numpy fallback's cumulative sums, term for term, so the same values).
 * The GIL is released during the loops.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stdint.h>

#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__)
/* floor() is one instruction (roundsd) where the CPU has SSE4.1, chosen at load time (the
 * default x86-64 target calls libm for it); the same exact result either way */
#define HOT __attribute__((target_clones("sse4.1", "default")))
#else
#define HOT
#endif

static int get_buffer(PyObject *o, Py_buffer *b, Py_ssize_t itemsize, int writable,
                      const char *name)
{
    if (PyObject_GetBuffer(o, b, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT
                                     | (writable ? PyBUF_WRITABLE : 0)) < 0)
        return -1;
    if (b->itemsize != itemsize) {
        PyErr_Format(PyExc_TypeError, "%s: expected items of %zd bytes, got %zd", name,
                     itemsize, b->itemsize);
        PyBuffer_Release(b);
        return -1;
    }
    return 0;
}

static inline int64_t clip_cell(double f, int64_t n)
{
    /* numpy: floor(...).astype(int64) + 1, clipped to [0, n + 1]; a value beyond the int64
     * range (or NaN, which numpy turns into INT64_MIN) only ever lands in the pad */
    if (!(f > -1.0))
        return 0;
    if (f >= (double)n)
        return n + 1;
    return (int64_t)f + 1;
}

typedef struct {
    const double *pts, *poses, *cs, *sn;
    Py_ssize_t K, H;
    double lo0, lo1, res;
    int64_t n0, n1;
} Job;

static inline __attribute__((always_inline)) int64_t cell_of(const Job *j, Py_ssize_t h,
                                                             Py_ssize_t k)
{
    double c = j->cs[h], s = j->sn[h], tx = j->poses[3 * h], ty = j->poses[3 * h + 1];
    double px = j->pts[2 * k], py = j->pts[2 * k + 1];
    double x = c * px - s * py + tx;
    double y = s * px + c * py + ty;
    double fx = floor((x - j->lo0) / j->res + 0.5);
    double fy = floor((y - j->lo1) / j->res + 0.5);
    return clip_cell(fx, j->n0) * (j->n1 + 2) + clip_cell(fy, j->n1);
}

/* parses the common arguments; on success the four input buffers are held in b[0..3] */
static int parse_job(PyObject *args, Job *j, Py_buffer b[4], PyObject **o_extra,
                     PyObject **o_out)
{
    PyObject *o[4];
    long long n0, n1;
    if (!PyArg_ParseTuple(args, "OOOOdddLLO|O", &o[0], &o[1], &o[2], &o[3], &j->lo0, &j->lo1,
                          &j->res, &n0, &n1, o_extra, o_out))
        return -1;
    static const char *names[4] = {"pts", "poses", "cs", "sn"};
    int nb = 0;
    for (; nb < 4; nb++)
        if (get_buffer(o[nb], &b[nb], 8, 0, names[nb]) < 0)
            goto fail;
    j->pts = b[0].buf;
    j->poses = b[1].buf;
    j->cs = b[2].buf;
    j->sn = b[3].buf;
    j->K = b[0].len / 16;
    j->H = b[1].len / 24;
    j->n0 = n0;
    j->n1 = n1;
    if (b[0].len != 16 * j->K || b[1].len != 24 * j->H || b[2].len != 8 * j->H
        || b[3].len != 8 * j->H || n0 < 1 || n1 < 1 || !(j->res > 0)) {
        PyErr_SetString(PyExc_ValueError, "_raster: inconsistent arguments");
        goto fail;
    }
    return 0;
fail:
    while (nb-- > 0)
        PyBuffer_Release(&b[nb]);
    return -1;
}

static void release(Py_buffer b[4])
{
    for (int i = 0; i < 4; i++)
        PyBuffer_Release(&b[i]);
}

HOT static void loop_cells(const Job *j, int64_t *out)
{
    for (Py_ssize_t h = 0; h < j->H; h++)
        for (Py_ssize_t k = 0; k < j->K; k++)
            out[h * j->K + k] = cell_of(j, h, k);
}

HOT static void loop_count(const Job *j, const uint8_t *mask, int64_t *out)
{
    for (Py_ssize_t h = 0; h < j->H; h++) {
        int64_t n = 0;
        for (Py_ssize_t k = 0; k < j->K; k++)
            n += mask[cell_of(j, h, k)] != 0;
        out[h] = n;
    }
}

HOT static void loop_gather_f32(const Job *j, const float *values, float *out)
{
    for (Py_ssize_t h = 0; h < j->H; h++)
        for (Py_ssize_t k = 0; k < j->K; k++)
            out[h * j->K + k] = values[cell_of(j, h, k)];
}

static PyObject *py_cells(PyObject *self, PyObject *args)
{
    Job j;
    Py_buffer b[4], bo;
    PyObject *o_out = NULL, *unused = NULL;
    (void)self;
    if (parse_job(args, &j, b, &o_out, &unused) < 0)
        return NULL;
    if (get_buffer(o_out, &bo, 8, 1, "out") < 0) {
        release(b);
        return NULL;
    }
    if (bo.len != 8 * j.H * j.K) {
        PyErr_SetString(PyExc_ValueError, "cells: out must hold H * K int64");
        PyBuffer_Release(&bo);
        release(b);
        return NULL;
    }
    int64_t *out = bo.buf;
    Py_BEGIN_ALLOW_THREADS
    loop_cells(&j, out);
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&bo);
    release(b);
    Py_RETURN_NONE;
}

static PyObject *py_count(PyObject *self, PyObject *args)
{
    Job j;
    Py_buffer b[4], bm, bo;
    PyObject *o_mask = NULL, *o_out = NULL;
    (void)self;
    if (parse_job(args, &j, b, &o_mask, &o_out) < 0)
        return NULL;
    if (o_out == NULL) {
        PyErr_SetString(PyExc_TypeError, "count: needs mask and out");
        release(b);
        return NULL;
    }
    if (get_buffer(o_mask, &bm, 1, 0, "mask") < 0) {
        release(b);
        return NULL;
    }
    if (get_buffer(o_out, &bo, 8, 1, "out") < 0) {
        PyBuffer_Release(&bm);
        release(b);
        return NULL;
    }
    if (bo.len != 8 * j.H || bm.len != (j.n0 + 2) * (j.n1 + 2)) {
        PyErr_SetString(PyExc_ValueError, "count: mask must be the padded raster, out H int64");
        PyBuffer_Release(&bo);
        PyBuffer_Release(&bm);
        release(b);
        return NULL;
    }
    const uint8_t *mask = bm.buf;
    int64_t *out = bo.buf;
    Py_BEGIN_ALLOW_THREADS
    loop_count(&j, mask, out);
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&bo);
    PyBuffer_Release(&bm);
    release(b);
    Py_RETURN_NONE;
}

static PyObject *py_gather_f32(PyObject *self, PyObject *args)
{
    Job j;
    Py_buffer b[4], bv, bo;
    PyObject *o_values = NULL, *o_out = NULL;
    (void)self;
    if (parse_job(args, &j, b, &o_values, &o_out) < 0)
        return NULL;
    if (o_out == NULL) {
        PyErr_SetString(PyExc_TypeError, "gather_f32: needs values and out");
        release(b);
        return NULL;
    }
    if (get_buffer(o_values, &bv, 4, 0, "values") < 0) {
        release(b);
        return NULL;
    }
    if (get_buffer(o_out, &bo, 4, 1, "out") < 0) {
        PyBuffer_Release(&bv);
        release(b);
        return NULL;
    }
    if (bo.len != 4 * j.H * j.K || bv.len != 4 * (j.n0 + 2) * (j.n1 + 2)) {
        PyErr_SetString(PyExc_ValueError,
                        "gather_f32: values must be the padded raster, out H * K float32");
        PyBuffer_Release(&bo);
        PyBuffer_Release(&bv);
        release(b);
        return NULL;
    }
    const float *values = bv.buf;
    float *out = bo.buf;
    Py_BEGIN_ALLOW_THREADS
    loop_gather_f32(&j, values, out);
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&bo);
    PyBuffer_Release(&bv);
    release(b);
    Py_RETURN_NONE;
}

HOT static void loop_icp_sums(const Job *j, const float *dist, const int32_t *near,
                              const double *mx, const double *my, int32_t n_map, float gate,
                              int32_t *pair, double *out)
{
    for (Py_ssize_t h = 0; h < j->H; h++) {
        /* pair[k]: the paired map reading, or -1; w = 1 or 0, exactly as the fallback's */
        double wsum = 0.0, sx = 0.0, sy = 0.0, qx = 0.0, qy = 0.0;
        for (Py_ssize_t k = 0; k < j->K; k++) {
            int64_t c = cell_of(j, h, k);
            int32_t m = near[c];
            /* an index beyond the map (inconsistent rasters, never built so) pairs nothing */
            int ok = dist[c] < gate && m >= 0 && m < n_map;
            pair[k] = ok ? m : -1;
            double w = ok ? 1.0 : 0.0;
            int32_t mm = ok ? m : 0;
            if (k == 0) {
                wsum = w;
                sx = w * mx[mm];
                sy = w * my[mm];
                qx = w * j->pts[0];
                qy = w * j->pts[1];
            } else {
                wsum += w;
                sx += w * mx[mm];
                sy += w * my[mm];
                qx += w * j->pts[2 * k];
                qy += w * j->pts[2 * k + 1];
            }
        }
        double safe = wsum > 1.0 ? wsum : 1.0;
        double pcx = sx / safe, pcy = sy / safe, qcx = qx / safe, qcy = qy / safe;
        double dot = 0.0, cross = 0.0;
        for (Py_ssize_t k = 0; k < j->K; k++) {
            int32_t m = pair[k];
            double w = m >= 0 ? 1.0 : 0.0;
            int32_t mm = m >= 0 ? m : 0;
            double dp0 = mx[mm] - pcx, dp1 = my[mm] - pcy;
            double dq0 = j->pts[2 * k] - qcx, dq1 = j->pts[2 * k + 1] - qcy;
            double a = w * (dq0 * dp0 + dq1 * dp1);
            double b = w * (dq0 * dp1 - dq1 * dp0);
            if (k == 0) {
                dot = a;
                cross = b;
            } else {
                dot += a;
                cross += b;
            }
        }
        double *o = out + 7 * h;
        o[0] = wsum;
        o[1] = pcx;
        o[2] = pcy;
        o[3] = qcx;
        o[4] = qcy;
        o[5] = dot;
        o[6] = cross;
    }
}

static PyObject *py_icp_sums(PyObject *self, PyObject *args)
{
    Job j;
    Py_buffer b[4], bd, bn, bx, by, bo;
    PyObject *o[4], *o_dist, *o_near, *o_mx, *o_my, *o_out;
    long long n0, n1;
    float gate;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOdddLLOOOOfO", &o[0], &o[1], &o[2], &o[3], &j.lo0, &j.lo1,
                          &j.res, &n0, &n1, &o_dist, &o_near, &o_mx, &o_my, &gate, &o_out))
        return NULL;
    static const char *names[4] = {"pts", "poses", "cs", "sn"};
    int nb = 0;
    for (; nb < 4; nb++)
        if (get_buffer(o[nb], &b[nb], 8, 0, names[nb]) < 0) {
            while (nb-- > 0)
                PyBuffer_Release(&b[nb]);
            return NULL;
        }
    j.pts = b[0].buf;
    j.poses = b[1].buf;
    j.cs = b[2].buf;
    j.sn = b[3].buf;
    j.K = b[0].len / 16;
    j.H = b[1].len / 24;
    j.n0 = n0;
    j.n1 = n1;
    int held = 0; /* extra buffers acquired so far */
    PyObject *res = NULL;
    if (get_buffer(o_dist, &bd, 4, 0, "dist") < 0)
        goto done;
    held = 1;
    if (get_buffer(o_near, &bn, 4, 0, "near") < 0)
        goto done;
    held = 2;
    if (get_buffer(o_mx, &bx, 8, 0, "map_x") < 0)
        goto done;
    held = 3;
    if (get_buffer(o_my, &by, 8, 0, "map_y") < 0)
        goto done;
    held = 4;
    if (get_buffer(o_out, &bo, 8, 1, "out") < 0)
        goto done;
    held = 5;
    Py_ssize_t cells = (Py_ssize_t)((n0 + 2) * (n1 + 2));
    if (b[0].len != 16 * j.K || b[1].len != 24 * j.H || b[2].len != 8 * j.H
        || b[3].len != 8 * j.H || n0 < 1 || n1 < 1 || !(j.res > 0) || bd.len != 4 * cells
        || bn.len != 4 * cells || bx.len != by.len || bx.len / 8 > INT32_MAX
        || bo.len != 8 * 7 * j.H) {
        PyErr_SetString(PyExc_ValueError, "icp_sums: inconsistent arguments");
        goto done;
    }
    int32_t *pair = PyMem_RawMalloc(sizeof(int32_t) * (size_t)(j.K > 0 ? j.K : 1));
    if (pair == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    Py_BEGIN_ALLOW_THREADS
    loop_icp_sums(&j, bd.buf, bn.buf, bx.buf, by.buf, (int32_t)(bx.len / 8), gate, pair,
                  bo.buf);
    Py_END_ALLOW_THREADS
    PyMem_RawFree(pair);
    Py_INCREF(Py_None);
    res = Py_None;
done:
    if (held >= 5)
        PyBuffer_Release(&bo);
    if (held >= 4)
        PyBuffer_Release(&by);
    if (held >= 3)
        PyBuffer_Release(&bx);
    if (held >= 2)
        PyBuffer_Release(&bn);
    if (held >= 1)
        PyBuffer_Release(&bd);
    release(b);
    return res;
}

static PyMethodDef methods[] = {
    {"cells", py_cells, METH_VARARGS,
     "cells(pts, poses, cs, sn, lo0, lo1, res, n0, n1, out) -> None"},
    {"count", py_count, METH_VARARGS,
     "count(pts, poses, cs, sn, lo0, lo1, res, n0, n1, mask, out) -> None"},
    {"gather_f32", py_gather_f32, METH_VARARGS,
     "gather_f32(pts, poses, cs, sn, lo0, lo1, res, n0, n1, values, out) -> None"},
    {"icp_sums", py_icp_sums, METH_VARARGS,
     "icp_sums(pts, poses, cs, sn, lo0, lo1, res, n0, n1, dist, near, map_x, map_y, gate, "
     "out) -> None"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_raster",
                                    "Raster look-ups of many poses' points (mcsmatch.matching"
                                    ".single)", -1, methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__raster(void) { return PyModule_Create(&module); }
