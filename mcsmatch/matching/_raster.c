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

static PyMethodDef methods[] = {
    {"cells", py_cells, METH_VARARGS,
     "cells(pts, poses, cs, sn, lo0, lo1, res, n0, n1, out) -> None"},
    {"count", py_count, METH_VARARGS,
     "count(pts, poses, cs, sn, lo0, lo1, res, n0, n1, mask, out) -> None"},
    {"gather_f32", py_gather_f32, METH_VARARGS,
     "gather_f32(pts, poses, cs, sn, lo0, lo1, res, n0, n1, values, out) -> None"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_raster",
                                    "Raster look-ups of many poses' points (mcsmatch.matching"
                                    ".single)", -1, methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__raster(void) { return PyModule_Create(&module); }
