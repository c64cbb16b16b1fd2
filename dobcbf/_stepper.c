/* dobcbf._stepper: CoreFilter.step's fast path, one C call from Python to the compiled core.
 *
 * The ctypes binding (dobcbf/core.py) spends more time in Python than the core spends stepping
 * (copies into ctypes buffers, numpy views copied out, the info dict built attribute by
 * attribute). This extension does the same work in C: it reads x and u_rl where they lie (exact
 * float64 ndarrays, C-contiguous, of the model's sizes), calls dobcbf_core_step through the
 * address ctypes resolved (so it links to nothing but Python and numpy), and builds u_safe and
 * the info dict with the keys, in the order, of CoreFilter's Python path. Anything else it
 * returns None for, and the Python path (checks, conversions, the same errors) takes over; a
 * non-zero core code is returned as an int for the Python path to raise.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>

#include <math.h>
#include <stdint.h>
#include <string.h>
#include <time.h>

#include "dobcbf_core.h"
#include "dobcbf_math.h" /* DOBCBF_SLACK_OUTSIDE_ENVELOPE, the core's finite slack = inf */

typedef int (*StepFn)(DobcbfCore *, const double *, const double *, DobcbfCoreOutput *);

/* What the info dict holds besides the common keys (CoreFilter._kind). */
enum { KIND_ROWS = 0, KIND_QUAD = 1, KIND_UNI = 2 };
#define N_STATUS 5

enum {
    K_H,
    K_D_HAT,
    K_BOUND,
    K_INTERVENED,
    K_SLACK,
    K_STATUS,
    K_SOLVE_US,
    K_MARGIN,
    K_IN_CLASS,
    K_OUT_OF_CLASS,
    K_LOSS_INTERVAL,
    K_ROWS,
    K_STEP_US,
    N_KEYS
};
static const char *const KEY_NAMES[N_KEYS] = {
    "h",      "d_hat",    "bound",  "intervened",           "slack",
    "status", "solve_us", "margin", "disturbance_in_class", "out_of_class",
    "thrust_loss_interval", "rows", "step_us"};
static PyObject *keys[N_KEYS];

typedef struct {
    PyObject_HEAD
    StepFn step;
    DobcbfCore *core;
    DobcbfCoreOutput *out;
    PyObject *out_owner; /* the ctypes CoreOutput that out points into, kept alive */
    PyObject *status_names[N_STATUS];
    npy_intp n, m, n_h, n_rows;
    int kind;
} Stepper;

static double now_us(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e6 + (double)ts.tv_nsec * 1e-3;
}

/* The data of obj if it is an exact float64 ndarray of shape (len,), C-contiguous, aligned and
 * in native byte order; NULL otherwise (the Python path converts it or names it). */
static const double *vector_data(PyObject *obj, npy_intp len) {
    PyArrayObject *a;
    if (!PyArray_CheckExact(obj)) {
        return NULL;
    }
    a = (PyArrayObject *)obj;
    if (PyArray_TYPE(a) != NPY_DOUBLE || PyArray_NDIM(a) != 1 || PyArray_DIM(a, 0) != len ||
        !PyArray_ISCARRAY_RO(a) || !PyArray_ISNOTSWAPPED(a)) {
        return NULL;
    }
    return (const double *)PyArray_DATA(a);
}

/* A new float64 array of shape (rows, cols) (cols 0: 1-D of rows) holding a copy of src. */
static PyObject *array_copy(const double *src, npy_intp rows, npy_intp cols) {
    npy_intp dims[2] = {rows, cols};
    PyObject *a = PyArray_SimpleNew(cols ? 2 : 1, dims, NPY_DOUBLE);
    if (a != NULL) {
        memcpy(PyArray_DATA((PyArrayObject *)a), src, (size_t)(rows * (cols ? cols : 1)) * 8);
    }
    return a;
}

/* info[keys[k]] = value, stealing the reference to value; -1 on error. */
static int put(PyObject *info, int k, PyObject *value) {
    int rc;
    if (value == NULL) {
        return -1;
    }
    rc = PyDict_SetItem(info, keys[k], value);
    Py_DECREF(value);
    return rc;
}

static PyObject *build_result(Stepper *s, double t0) {
    const DobcbfCoreOutput *o = s->out;
    PyObject *u_safe, *info, *status;
    int ok;
    if (o->status < 0 || o->status >= N_STATUS) {
        PyErr_Format(PyExc_RuntimeError, "compiled core returned status %d", o->status);
        return NULL;
    }
    u_safe = array_copy(o->u_safe, s->m, 0);
    info = PyDict_New();
    if (u_safe == NULL || info == NULL) {
        Py_XDECREF(u_safe);
        Py_XDECREF(info);
        return NULL;
    }
    status = s->status_names[o->status];
    Py_INCREF(status);
    ok = put(info, K_H, array_copy(o->h, s->n_h, 0)) == 0 &&
         put(info, K_D_HAT, array_copy(o->d_hat, s->n, 0)) == 0 &&
         put(info, K_BOUND, PyFloat_FromDouble(o->bound)) == 0 &&
         put(info, K_INTERVENED, PyBool_FromLong(o->status != 0)) == 0 &&
         put(info, K_SLACK,
             PyFloat_FromDouble(o->slack >= DOBCBF_SLACK_OUTSIDE_ENVELOPE ? HUGE_VAL : o->slack)) ==
             0 &&
         put(info, K_STATUS, status) == 0 &&
         put(info, K_SOLVE_US, PyFloat_FromDouble(o->solve_us)) == 0;
    if (ok && s->kind != KIND_ROWS) {
        ok = put(info, K_MARGIN, PyFloat_FromDouble(o->margin)) == 0;
    }
    if (ok && s->kind == KIND_QUAD) {
        PyObject *interval = o->in_class ? Py_BuildValue("(dd)", o->loss_lo, o->loss_hi)
                                         : (Py_INCREF(Py_None), Py_None);
        ok = put(info, K_IN_CLASS, PyBool_FromLong(o->in_class != 0)) == 0 &&
             put(info, K_OUT_OF_CLASS, PyBool_FromLong(o->out_of_class != 0)) == 0 &&
             put(info, K_LOSS_INTERVAL, interval) == 0;
    }
    if (ok && s->kind == KIND_ROWS) {
        PyObject *a = array_copy(o->A, s->n_rows, s->m), *b = array_copy(o->b, s->n_rows, 0);
        PyObject *rows = (a != NULL && b != NULL) ? PyTuple_Pack(2, a, b) : NULL;
        Py_XDECREF(a);
        Py_XDECREF(b);
        ok = put(info, K_ROWS, rows) == 0;
    }
    ok = ok && put(info, K_STEP_US, PyFloat_FromDouble(now_us() - t0)) == 0;
    if (!ok) {
        Py_DECREF(u_safe);
        Py_DECREF(info);
        return NULL;
    }
    return Py_BuildValue("(NN)", u_safe, info);
}

/* step(x, u_rl): (u_safe, info); None where the Python path must take the inputs; the core's
 * non-zero code as an int. */
static PyObject *stepper_step(Stepper *s, PyObject *const *args, Py_ssize_t nargs) {
    const double *x, *u;
    double t0;
    int rc;
    if (nargs != 2) {
        PyErr_Format(PyExc_TypeError, "step takes (x, u_rl), got %zd arguments", nargs);
        return NULL;
    }
    t0 = now_us();
    x = vector_data(args[0], s->n);
    u = vector_data(args[1], s->m);
    if (x == NULL || u == NULL) {
        Py_RETURN_NONE;
    }
    rc = s->step(s->core, x, u, s->out);
    if (rc != 0) {
        return PyLong_FromLong(rc);
    }
    return build_result(s, t0);
}

static int stepper_init(Stepper *s, PyObject *args, PyObject *kwds) {
    static char *kwlist[] = {"step_address", "core", "out", "out_owner", "n", "m",
                             "n_h", "n_rows", "kind", "status_names", NULL};
    unsigned long long step_addr, core_addr, out_addr;
    PyObject *owner, *names;
    Py_ssize_t n, m, n_h, n_rows;
    int kind, i;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "KKKOnnnniO!", kwlist, &step_addr, &core_addr,
                                     &out_addr, &owner, &n, &m, &n_h, &n_rows, &kind,
                                     &PyTuple_Type, &names)) {
        return -1;
    }
    if (!step_addr || !core_addr || !out_addr || kind < KIND_ROWS || kind > KIND_UNI ||
        n < 1 || n > DOBCBF_CORE_MAX_STATES || m < 1 || m > DOBCBF_CORE_MAX_INPUTS ||
        n_h < 0 || n_h > DOBCBF_CORE_MAX_BARRIERS || n_rows < 0 ||
        n_rows > DOBCBF_CORE_MAX_BARRIERS || PyTuple_GET_SIZE(names) != N_STATUS) {
        PyErr_SetString(PyExc_ValueError, "Stepper: an address, size or kind out of range");
        return -1;
    }
    s->step = (StepFn)(uintptr_t)step_addr;
    s->core = (DobcbfCore *)(uintptr_t)core_addr;
    s->out = (DobcbfCoreOutput *)(uintptr_t)out_addr;
    Py_INCREF(owner);
    Py_XDECREF(s->out_owner);
    s->out_owner = owner;
    for (i = 0; i < N_STATUS; i++) {
        PyObject *name = PyTuple_GET_ITEM(names, i);
        Py_INCREF(name);
        Py_XDECREF(s->status_names[i]);
        s->status_names[i] = name;
    }
    s->n = n;
    s->m = m;
    s->n_h = n_h;
    s->n_rows = n_rows;
    s->kind = kind;
    return 0;
}

static void stepper_dealloc(Stepper *s) {
    int i;
    Py_XDECREF(s->out_owner);
    for (i = 0; i < N_STATUS; i++) {
        Py_XDECREF(s->status_names[i]);
    }
    Py_TYPE(s)->tp_free((PyObject *)s);
}

static PyMethodDef stepper_methods[] = {
    {"step", (PyCFunction)(void (*)(void))stepper_step, METH_FASTCALL,
     "step(x, u_rl) -> (u_safe, info) | None | int: CoreFilter.step's fast path."},
    {NULL, NULL, 0, NULL}};

static PyTypeObject StepperType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "dobcbf._stepper.Stepper",
    .tp_basicsize = sizeof(Stepper),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "One compiled filter instance's step, called from Python without ctypes.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)stepper_init,
    .tp_dealloc = (destructor)stepper_dealloc,
    .tp_methods = stepper_methods,
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "dobcbf._stepper",
                                    "CoreFilter.step's fast path (see dobcbf/core.py).", -1,
                                    NULL, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__stepper(void) {
    PyObject *mod;
    int k;
    import_array();
    if (PyType_Ready(&StepperType) < 0) {
        return NULL;
    }
    for (k = 0; k < N_KEYS; k++) {
        if (keys[k] == NULL && (keys[k] = PyUnicode_InternFromString(KEY_NAMES[k])) == NULL) {
            return NULL;
        }
    }
    mod = PyModule_Create(&module);
    if (mod == NULL) {
        return NULL;
    }
    Py_INCREF(&StepperType);
    if (PyModule_AddObject(mod, "Stepper", (PyObject *)&StepperType) < 0) {
        Py_DECREF(&StepperType);
        Py_DECREF(mod);
        return NULL;
    }
    if (PyModule_AddIntConstant(mod, "ABI", DOBCBF_CORE_ABI) < 0) {
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
