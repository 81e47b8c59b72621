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

/* holds the four input buffers in b[0..3] and fills j; on failure releases what it held */
static int job_from(PyObject *o[4], long long n0, long long n1, Job *j, Py_buffer b[4])
{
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

/* parses the common arguments; on success the four input buffers are held in b[0..3] */
static int parse_job(PyObject *args, Job *j, Py_buffer b[4], PyObject **o_extra,
                     PyObject **o_out)
{
    PyObject *o[4];
    long long n0, n1;
    if (!PyArg_ParseTuple(args, "OOOOdddLLO|O", &o[0], &o[1], &o[2], &o[3], &j->lo0, &j->lo1,
                          &j->res, &n0, &n1, o_extra, o_out))
        return -1;
    return job_from(o, n0, n1, j, b);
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

/* the loops behind count and gather_f32, over a padded raster of values into out */
typedef void (*RasterLoop)(const Job *j, const void *values, void *out);

HOT static void loop_count(const Job *j, const void *values, void *out)
{
    const uint8_t *mask = values;
    int64_t *o = out;
    for (Py_ssize_t h = 0; h < j->H; h++) {
        int64_t n = 0;
        for (Py_ssize_t k = 0; k < j->K; k++)
            n += mask[cell_of(j, h, k)] != 0;
        o[h] = n;
    }
}

HOT static void loop_gather_f32(const Job *j, const void *values, void *out)
{
    const float *v = values;
    float *o = out;
    for (Py_ssize_t h = 0; h < j->H; h++)
        for (Py_ssize_t k = 0; k < j->K; k++)
            o[h * j->K + k] = v[cell_of(j, h, k)];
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

/* count and gather_f32: the common arguments, then a padded raster of `item`-byte values
 * and an output of `out_item`-byte values, `per_point` ? H * K : H of them, and `loop` over
 * them with the GIL released */
static PyObject *raster_call(PyObject *args, const char *fn, Py_ssize_t item,
                             Py_ssize_t out_item, int per_point, RasterLoop loop)
{
    Job j;
    Py_buffer b[4], bv, bo;
    PyObject *o_values = NULL, *o_out = NULL;
    if (parse_job(args, &j, b, &o_values, &o_out) < 0)
        return NULL;
    if (o_out == NULL) {
        PyErr_Format(PyExc_TypeError, "%s: needs a raster and out", fn);
        release(b);
        return NULL;
    }
    if (get_buffer(o_values, &bv, item, 0, "raster") < 0) {
        release(b);
        return NULL;
    }
    PyObject *res = NULL;
    if (get_buffer(o_out, &bo, out_item, 1, "out") < 0)
        goto no_out;
    if (bo.len != out_item * j.H * (per_point ? j.K : 1)
        || bv.len != item * (j.n0 + 2) * (j.n1 + 2)) {
        PyErr_Format(PyExc_ValueError, "%s: the raster must be the padded one, out %s values",
                     fn, per_point ? "H * K" : "H");
        goto done;
    }
    Py_BEGIN_ALLOW_THREADS
    loop(&j, bv.buf, bo.buf);
    Py_END_ALLOW_THREADS
    Py_INCREF(Py_None);
    res = Py_None;
done:
    PyBuffer_Release(&bo);
no_out:
    PyBuffer_Release(&bv);
    release(b);
    return res;
}

static PyObject *py_count(PyObject *self, PyObject *args)
{
    (void)self; /* out[h]: readings of pose h whose cell is nonzero in the uint8 mask */
    return raster_call(args, "count", 1, 8, 0, loop_count);
}

static PyObject *py_gather_f32(PyObject *self, PyObject *args)
{
    (void)self; /* out[h, k]: the float32 value of the cell of reading k moved by pose h */
    return raster_call(args, "gather_f32", 4, 4, 1, loop_gather_f32);
}

HOT static void loop_icp_sums(const Job *j, const float *dist, const int32_t *near,
                              const double *mx, const double *my, int32_t n_map, float gate,
                              int32_t *pair, double *out)
{
    for (Py_ssize_t h = 0; h < j->H; h++) {
        /* pair[k]: the paired map reading, or -1; w = 1 or 0, exactly as the fallback's.
         * Every sum starts at -0.0, the exact identity of IEEE addition (-0.0 + x == x for
         * every x, -0.0 and +0.0 included), so each is its first term's bits, then the same
         * sums in order: numpy's cumulative sums, term for term */
        double wsum = -0.0, sx = -0.0, sy = -0.0, qx = -0.0, qy = -0.0;
        for (Py_ssize_t k = 0; k < j->K; k++) {
            int64_t c = cell_of(j, h, k);
            int32_t m = near[c];
            /* an index beyond the map (inconsistent rasters, never built so) pairs nothing */
            int ok = dist[c] < gate && m >= 0 && m < n_map;
            pair[k] = ok ? m : -1;
            double w = ok ? 1.0 : 0.0;
            int32_t mm = ok ? m : 0;
            wsum += w;
            sx += w * mx[mm];
            sy += w * my[mm];
            qx += w * j->pts[2 * k];
            qy += w * j->pts[2 * k + 1];
        }
        double safe = wsum > 1.0 ? wsum : 1.0;
        double pcx = sx / safe, pcy = sy / safe, qcx = qx / safe, qcy = qy / safe;
        double dot = -0.0, cross = -0.0;
        for (Py_ssize_t k = 0; k < j->K; k++) {
            int32_t m = pair[k];
            double w = m >= 0 ? 1.0 : 0.0;
            int32_t mm = m >= 0 ? m : 0;
            double dp0 = mx[mm] - pcx, dp1 = my[mm] - pcy;
            double dq0 = j->pts[2 * k] - qcx, dq1 = j->pts[2 * k + 1] - qcy;
            dot += w * (dq0 * dp0 + dq1 * dp1);
            cross += w * (dq0 * dp1 - dq1 * dp0);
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
    Py_buffer b[4];
    PyObject *o[4], *o_dist, *o_near, *o_mx, *o_my, *o_out;
    long long n0, n1;
    float gate;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOdddLLOOOOfO", &o[0], &o[1], &o[2], &o[3], &j.lo0, &j.lo1,
                          &j.res, &n0, &n1, &o_dist, &o_near, &o_mx, &o_my, &gate, &o_out))
        return NULL;
    if (job_from(o, n0, n1, &j, b) < 0)
        return NULL;
    /* the extra buffers: dist, near, map_x, map_y (read) and out (written) */
    PyObject *ox[5] = {o_dist, o_near, o_mx, o_my, o_out};
    static const char *xnames[5] = {"dist", "near", "map_x", "map_y", "out"};
    static const Py_ssize_t xitem[5] = {4, 4, 8, 8, 8};
    Py_buffer x[5];
    int held = 0; /* extra buffers acquired so far */
    PyObject *res = NULL;
    for (; held < 5; held++)
        if (get_buffer(ox[held], &x[held], xitem[held], held == 4, xnames[held]) < 0)
            goto done;
    Py_ssize_t cells = (Py_ssize_t)((n0 + 2) * (n1 + 2));
    if (x[0].len != 4 * cells || x[1].len != 4 * cells || x[2].len != x[3].len
        || x[2].len / 8 > INT32_MAX || x[4].len != 8 * 7 * j.H) {
        PyErr_SetString(PyExc_ValueError, "icp_sums: inconsistent arguments");
        goto done;
    }
    int32_t *pair = PyMem_RawMalloc(sizeof(int32_t) * (size_t)(j.K > 0 ? j.K : 1));
    if (pair == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    Py_BEGIN_ALLOW_THREADS
    loop_icp_sums(&j, x[0].buf, x[1].buf, x[2].buf, x[3].buf, (int32_t)(x[2].len / 8), gate,
                  pair, x[4].buf);
    Py_END_ALLOW_THREADS
    PyMem_RawFree(pair);
    Py_INCREF(Py_None);
    res = Py_None;
done:
    while (held-- > 0)
        PyBuffer_Release(&x[held]);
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
