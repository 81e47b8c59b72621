/*
 * mcsmatch._sensor: the sensor model's endpoint classification in one pass (issue 11, the
 * p95 time per localisation query; used by RangeImage.classify_xy in mcsmatch/scoring.py).
 *
 * numpy computes each endpoint's range rho and nearest beam idx (hypot, arctan2, beam_of: the
 * transcendental functions stay numpy's); this loop does the rest, which in numpy is two dozen
 * array passes with (m, 2w+1) temporaries. The arithmetic is the numpy code's, operation by
 * operation, in IEEE double (ISO C99: no contraction into fused multiply-adds):
 *
 *     ok       = idx >= 0 and rho >= min_range and rho < max_range
 *     tol      = k * (sigma_0 + sigma_rel * rho)
 *     hit      = any over the window of |surface - rho| <= tol      (NaN: no)
 *     conflict = free_min - tol > rho                               (NaN: no)
 *     occluded = free_range[idx] + tol < rho                        (NaN: no)
 *     code     = 3 if not ok, else 0 hit, 1 conflict, 2 occluded, 3 outside (first that holds)
 *
 *   classify(rho, idx, surf, free_min, free_range, w, min_range, max_range, k, sigma_0,
 *            sigma_rel, out) -> None
 * rho (M,) float64, idx (M,) int64, surf (n, 2w+1) float64, free_min and free_range (n,)
 * float64, out (M,) int8; all C-contiguous. The GIL is released during the loop.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stdint.h>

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

typedef struct {
    const double *rho, *surf, *free_min, *free_range;
    const int64_t *idx;
    int8_t *out;
    Py_ssize_t M, n, W;
    double min_range, max_range, k, s0, srel;
} Job;

static void run(const Job *j)
{
    for (Py_ssize_t i = 0; i < j->M; i++) {
        double r = j->rho[i];
        int64_t b = j->idx[i];
        int8_t code = 3;
        if (b >= 0 && b < j->n && r >= j->min_range && r < j->max_range) {
            double tol = j->k * (j->s0 + j->srel * r);
            const double *s = j->surf + b * j->W;
            int hit = 0;
            for (Py_ssize_t c = 0; c < j->W; c++)
                hit |= fabs(s[c] - r) <= tol;
            if (hit)
                code = 0;
            else if (j->free_min[b] - tol > r)
                code = 1;
            else if (j->free_range[b] + tol < r)
                code = 2;
        }
        j->out[i] = code;
    }
}

static PyObject *py_classify(PyObject *self, PyObject *args)
{
    PyObject *o[6];
    Py_ssize_t w;
    Job j;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOOndddddO", &o[0], &o[1], &o[2], &o[3], &o[4],
                          &w, &j.min_range, &j.max_range, &j.k, &j.s0, &j.srel, &o[5]))
        return NULL;
    static const Py_ssize_t sizes[6] = {8, 8, 8, 8, 8, 1};
    static const char *names[6] = {"rho", "idx", "surf", "free_min", "free_range", "out"};
    Py_buffer b[6];
    int nb = 0;
    for (; nb < 6; nb++)
        if (get_buffer(o[nb], &b[nb], sizes[nb], nb == 5, names[nb]) < 0)
            goto release;
    j.M = b[0].len / 8;
    j.n = b[3].len / 8;
    j.W = 2 * w + 1;
    if (w < 0 || b[1].len != 8 * j.M || b[5].len != j.M || b[4].len != 8 * j.n
        || b[2].len != 8 * j.n * j.W) {
        PyErr_SetString(PyExc_ValueError, "classify: inconsistent array lengths");
        goto release;
    }
    j.rho = b[0].buf;
    j.idx = b[1].buf;
    j.surf = b[2].buf;
    j.free_min = b[3].buf;
    j.free_range = b[4].buf;
    j.out = b[5].buf;
    Py_BEGIN_ALLOW_THREADS
    run(&j);
    Py_END_ALLOW_THREADS
    while (nb-- > 0)
        PyBuffer_Release(&b[nb]);
    Py_RETURN_NONE;
release:
    while (nb-- > 0)
        PyBuffer_Release(&b[nb]);
    return NULL;
}

static PyMethodDef methods[] = {
    {"classify", py_classify, METH_VARARGS,
     "classify(rho, idx, surf, free_min, free_range, w, min_range, max_range, k, sigma_0, "
     "sigma_rel, out) -> None"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_sensor",
                                    "The sensor model's endpoint classification "
                                    "(mcsmatch.scoring)", -1, methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__sensor(void) { return PyModule_Create(&module); }
