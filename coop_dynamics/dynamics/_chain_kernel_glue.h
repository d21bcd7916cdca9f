/*
 * The shared helpers of the compiled kernel's Python glue (../_chain_kernel.c, its one includer): a checked
 * float64 buffer (Buf, get_buffer, release), the status codes as Python errors, and the argument readers every
 * entry point starts with (open_call: the packed constants; get_int; samples). No numpy headers: every array
 * is a C-contiguous float64 buffer of the size the entry point asks for.
 */
#ifndef COOP_CHAIN_KERNEL_GLUE_H
#define COOP_CHAIN_KERNEL_GLUE_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include "csrc/kernel.h"

typedef struct {
    Py_buffer view;
    int held;
} Buf;

static int get_buffer(PyObject *obj, Buf *b, Py_ssize_t want, int writable, const char *what)
{
    if (PyObject_GetBuffer(obj, &b->view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0)) < 0)
        return -1;
    b->held = 1;
    if (b->view.itemsize != 8 || (b->view.format && strcmp(b->view.format, "d") != 0)) {
        PyErr_Format(PyExc_TypeError, "%s: expected a float64 buffer", what);
        return -1;
    }
    if (want >= 0 && b->view.len / 8 != want) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd values, got %zd", what, want, b->view.len / 8);
        return -1;
    }
    return 0;
}

static Py_ssize_t nvalues(const Buf *b) { return b->view.len / 8; }

static void release(Buf *bufs, int count)
{
    for (int i = 0; i < count; i++)
        if (bufs[i].held) PyBuffer_Release(&bufs[i].view);
}

static PyObject *status_error(int rc)
{
    switch (rc) {
    case SINGULAR_BLOCK: PyErr_SetString(PyExc_ArithmeticError, "singular:I~ (merged inertia)"); break;
    case SINGULAR_SCHUR: PyErr_SetString(PyExc_ArithmeticError, "singular:Lambda I~^-1 Lambda^T (grasp constraint)"); break;
    case SINGULAR_GQG: PyErr_SetString(PyExc_ArithmeticError, "singular:G^T Q G (optimal distribution)"); break;
    case SINGULAR_INERTIAL: PyErr_SetString(PyExc_ArithmeticError, "singular:W M* W^T (inertial split)"); break;
    case NON_FINITE: PyErr_SetString(PyExc_ArithmeticError, "nonfinite:value in the closed-chain kernel"); break;
    case NO_MEMORY: PyErr_NoMemory(); break;
    default: PyErr_SetString(PyExc_ValueError, "closed-chain kernel: constants and sizes disagree"); break;
    }
    return NULL;
}

/* args[0] = constants (unpacked into k); bufs zeroed */
static int open_call(PyObject *const *args, Py_ssize_t nargs, Py_ssize_t want, const char *usage, Buf *b, int nbuf,
                     Model *k)
{
    memset(b, 0, sizeof(Buf) * nbuf);
    if (nargs != want) {
        PyErr_Format(PyExc_TypeError, "expected %s", usage);
        return -1;
    }
    if (get_buffer(args[0], &b[0], -1, 0, "consts") < 0) return -1;
    int rc = unpack(b[0].view.buf, nvalues(&b[0]), k);
    if (rc) {
        status_error(rc);
        return -1;
    }
    return 0;
}

static int get_int(PyObject *o, int lo, int hi, const char *what, int *out)
{
    long v = PyLong_AsLong(o);
    if (v == -1 && PyErr_Occurred()) return -1;
    if (v < lo || v > hi) {
        PyErr_Format(PyExc_ValueError, "%s: %ld out of range", what, v);
        return -1;
    }
    *out = (int)v;
    return 0;
}

/* batch size T of joint arrays of length T N */
static int samples(const Model *k, const Buf *b, const char *what, Py_ssize_t *T)
{
    Py_ssize_t len = nvalues(b);
    if (len == 0 || len % k->N) {
        PyErr_Format(PyExc_ValueError, "%s: expected a multiple of %d values, got %zd", what, k->N, len);
        return -1;
    }
    *T = len / k->N;
    return 0;
}

#endif
