/*
 * The Python glue of the compiled closed-chain kernel (coop_dynamics/dynamics/kernel.py wraps it): every entry
 * point checks its arguments' types and sizes once here, then calls the numerics of csrc/ (csrc/kernel.h says
 * which file holds which family, and names every offset of the buffers; _chain_kernel_glue.h has the helpers
 * shared by the entry points). No numpy headers: every array is a C-contiguous float64 buffer of the size
 * checked below; status codes become ArithmeticError("singular:...", "nonfinite:..."), ValueError or MemoryError.
 */
#include "_chain_kernel_glue.h"  /* Buf, get_buffer, release, status_error, open_call, get_int, samples */

/* arm_terms(consts, arm, q_arm, dq_arm, out): out = [I_m n*n, Re_m n, J 6*n, Jdot qdot 6, p_e 3, R_e 9, twist 6] */
static PyObject *py_arm_terms(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[4];
    Model k;
    PyObject *result = NULL;
    int a;
    if (open_call(args, nargs, 5, "arm_terms(consts, arm, q, dq, out)", b, 4, &k) < 0) goto done;
    if (get_int(args[1], 0, k.r - 1, "arm", &a) < 0) goto done;
    {
        const int n = k.n[a];
        if (get_buffer(args[2], &b[1], n, 0, "q") < 0 || get_buffer(args[3], &b[2], n, 0, "dq") < 0
            || get_buffer(args[4], &b[3], n * n + n + 6 * n + 24, 1, "out") < 0)
            goto done;
        Arm A;
        arm_compute(k.arm[a], b[1].view.buf, b[2].view.buf, k.g, &A, ARM_FORWARD);
        double *o = b[3].view.buf;
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) *o++ = A.M[i][j];
        for (int i = 0; i < n; i++) *o++ = A.re[i];
        for (int x = 0; x < 6; x++)
            for (int j = 0; j < n; j++) *o++ = A.J[x][j];
        for (int x = 0; x < 6; x++) *o++ = A.jdq[x];
        for (int x = 0; x < 3; x++) *o++ = A.pe[x];
        for (int x = 0; x < 9; x++) *o++ = A.Re[x];
        for (int x = 0; x < 6; x++) *o++ = A.ve[x];
        result = Py_None;
        Py_INCREF(result);
    }
done:
    release(b, 4);
    return result;
}

/* forward_dynamics(consts, obj, q, dq, tau, ddq_out, wrenches_out (r d)) */
static PyObject *py_forward_dynamics(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[7];
    Model k;
    PyObject *result = NULL;
    if (open_call(args, nargs, 7, "forward_dynamics(consts, obj, q, dq, tau, ddq_out, wrenches_out)", b, 7, &k) < 0)
        goto done;
    if (get_buffer(args[1], &b[1], PAYLOAD, 0, "obj") < 0 || get_buffer(args[2], &b[2], k.N, 0, "q") < 0
        || get_buffer(args[3], &b[3], k.N, 0, "dq") < 0 || get_buffer(args[4], &b[4], k.N, 0, "tau") < 0
        || get_buffer(args[5], &b[5], k.N, 1, "ddq_out") < 0 || get_buffer(args[6], &b[6], k.r * k.d, 1, "wrenches_out") < 0)
        goto done;
    {
        int rc = OK;
        const double *q = b[2].view.buf, *dq = b[3].view.buf, *tau = b[4].view.buf;
        for (int i = 0; i < k.N; i++)
            if (!(isfinite(q[i]) && isfinite(dq[i]) && isfinite(tau[i]))) rc = NON_FINITE;
        if (!rc) {
            Py_BEGIN_ALLOW_THREADS
            Chain C;
            chain_compute(&k, b[1].view.buf, q, dq, &C, ARM_FORWARD);
            rc = forward_dynamics(&k, &C, tau, b[5].view.buf, b[6].view.buf);
            Py_END_ALLOW_THREADS
        }
        if (rc) { status_error(rc); goto done; }
        result = Py_None;
        Py_INCREF(result);
    }
done:
    release(b, 7);
    return result;
}

/* rk4_step(consts, obj, q, dq, tau, h, q_out, dq_out) -> violation of the new state */
static PyObject *py_rk4_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[7];
    Model k;
    PyObject *result = NULL;
    if (open_call(args, nargs, 8, "rk4_step(consts, obj, q, dq, tau, h, q_out, dq_out)", b, 7, &k) < 0) goto done;
    double h = PyFloat_AsDouble(args[5]);
    if (h == -1.0 && PyErr_Occurred()) goto done;
    if (get_buffer(args[1], &b[1], PAYLOAD, 0, "obj") < 0 || get_buffer(args[2], &b[2], k.N, 0, "q") < 0
        || get_buffer(args[3], &b[3], k.N, 0, "dq") < 0 || get_buffer(args[4], &b[4], k.N, 0, "tau") < 0
        || get_buffer(args[6], &b[5], k.N, 1, "q_out") < 0 || get_buffer(args[7], &b[6], k.N, 1, "dq_out") < 0)
        goto done;
    {
        double viol = 0.0;
        int rc;
        Py_BEGIN_ALLOW_THREADS
        rc = rk4_step(&k, b[1].view.buf, b[2].view.buf, b[3].view.buf, b[4].view.buf, h, b[5].view.buf, b[6].view.buf,
                      &viol);
        Py_END_ALLOW_THREADS
        if (rc) { status_error(rc); goto done; }
        result = PyFloat_FromDouble(viol);
    }
done:
    release(b, 7);
    return result;
}

/* plant_step(consts, obj, q, dq, tau, h, trigger, tolerance, q_out, dq_out, info): plant_step above (trigger inf:
 * never project); info has PLANT_INFO values */
static PyObject *py_plant_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[8];
    Model k;
    PyObject *result = NULL;
    if (open_call(args, nargs, 11, "plant_step(consts, obj, q, dq, tau, h, trigger, tolerance, q_out, dq_out, info)", b,
                  8, &k) < 0)
        goto done;
    const double h = PyFloat_AsDouble(args[5]), trigger = PyFloat_AsDouble(args[6]), tol = PyFloat_AsDouble(args[7]);
    if (PyErr_Occurred()) goto done;
    if (get_buffer(args[1], &b[1], PAYLOAD, 0, "obj") < 0 || get_buffer(args[2], &b[2], k.N, 0, "q") < 0
        || get_buffer(args[3], &b[3], k.N, 0, "dq") < 0 || get_buffer(args[4], &b[4], k.N, 0, "tau") < 0
        || get_buffer(args[8], &b[5], k.N, 1, "q_out") < 0 || get_buffer(args[9], &b[6], k.N, 1, "dq_out") < 0
        || get_buffer(args[10], &b[7], PLANT_INFO, 1, "info") < 0)
        goto done;
    {
        /* one step is ~20-60 us: the GIL stays (see RELEASE_GIL_FROM) */
        int rc = plant_step(&k, b[1].view.buf, b[2].view.buf, b[3].view.buf, b[4].view.buf, h, trigger, tol,
                            b[5].view.buf, b[6].view.buf, b[7].view.buf);
        if (rc) { status_error(rc); goto done; }
        result = Py_None;
        Py_INCREF(result);
    }
done:
    release(b, 8);
    return result;
}

/* project(consts, obj, q, dq, tolerance, q_out, dq_out) -> True when the loop closed: q_out, dq_out on the
 * constraint manifold (position by Gauss-Newton, rates in the metric of I~) */
static PyObject *py_project(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[6];
    Model k;
    PyObject *result = NULL;
    if (open_call(args, nargs, 7, "project(consts, obj, q, dq, tolerance, q_out, dq_out)", b, 6, &k) < 0) goto done;
    double tol = PyFloat_AsDouble(args[4]);
    if (tol == -1.0 && PyErr_Occurred()) goto done;
    if (get_buffer(args[1], &b[1], PAYLOAD, 0, "obj") < 0 || get_buffer(args[2], &b[2], k.N, 0, "q") < 0
        || get_buffer(args[3], &b[3], k.N, 0, "dq") < 0 || get_buffer(args[5], &b[4], k.N, 1, "q_out") < 0
        || get_buffer(args[6], &b[5], k.N, 1, "dq_out") < 0)
        goto done;
    {
        double *qo = b[4].view.buf, *dqo = b[5].view.buf;
        memcpy(qo, b[2].view.buf, sizeof(double) * k.N);
        memcpy(dqo, b[3].view.buf, sizeof(double) * k.N);
        int closed, rc = OK;
        Py_BEGIN_ALLOW_THREADS
        closed = project_position(&k, b[1].view.buf, qo, tol, 20) == 0;
        if (closed) rc = project_velocity(&k, b[1].view.buf, qo, dqo);
        Py_END_ALLOW_THREADS
        if (rc) { status_error(rc); goto done; }
        result = PyBool_FromLong(closed);
    }
done:
    release(b, 6);
    return result;
}

/* violation(consts, q, dq) -> largest disagreement of the arms on the object's pose, and of Lambda dq */
static PyObject *py_violation(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[3];
    Model k;
    PyObject *result = NULL;
    if (open_call(args, nargs, 3, "violation(consts, q, dq)", b, 3, &k) < 0) goto done;
    if (get_buffer(args[1], &b[1], k.N, 0, "q") < 0 || get_buffer(args[2], &b[2], k.N, 0, "dq") < 0) goto done;
    {
        const double zero_obj[PAYLOAD] = {0};
        Chain C;
        chain_compute(&k, zero_obj, b[1].view.buf, b[2].view.buf, &C, ARM_KINEMATICS);
        result = PyFloat_FromDouble(violation(&k, &C, b[2].view.buf));
    }
done:
    release(b, 3);
    return result;
}

/* loop_error(consts, q) -> max |[dp; log(R_m R_1^T)]| over arms and task rows */
static PyObject *py_loop_error(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[2];
    Model k;
    PyObject *result = NULL;
    if (open_call(args, nargs, 2, "loop_error(consts, q)", b, 2, &k) < 0) goto done;
    if (get_buffer(args[1], &b[1], k.N, 0, "q") < 0) goto done;
    result = PyFloat_FromDouble(loop_error(&k, b[1].view.buf));
done:
    release(b, 2);
    return result;
}

/* object_state(consts, q, dq, out): out = [position of C 3, rotation 9, twist [v_C; w] 6] through arm 1 */
static PyObject *py_object_state(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[4];
    Model k;
    PyObject *result = NULL;
    if (open_call(args, nargs, 4, "object_state(consts, q, dq, out)", b, 4, &k) < 0) goto done;
    if (get_buffer(args[1], &b[1], k.N, 0, "q") < 0 || get_buffer(args[2], &b[2], k.N, 0, "dq") < 0
        || get_buffer(args[3], &b[3], OBJECT_STATE, 1, "out") < 0)
        goto done;
    object_state(&k, b[1].view.buf, b[2].view.buf, b[3].view.buf);
    result = Py_None;
    Py_INCREF(result);
done:
    release(b, 4);
    return result;
}

/* args[1..7] of inverse_dynamics and capacity: objs (P payloads), q, dq, ddq (T samples), method, weights, bounds
 * into b[1] objs, b[2] q, b[3] dq, b[4] ddq, b[5] weights, b[6] bounds */
static int id_arguments(const Model *k, PyObject *const *args, Buf *b, int *method, Py_ssize_t *T, Py_ssize_t *P)
{
    if (get_int(args[5], 0, METHODS - 1, "method", method) < 0) return -1;
    if (get_buffer(args[1], &b[1], -1, 0, "objs") < 0 || get_buffer(args[2], &b[2], -1, 0, "q") < 0
        || samples(k, &b[2], "q", T) < 0 || get_buffer(args[3], &b[3], *T * k->N, 0, "dq") < 0
        || get_buffer(args[4], &b[4], *T * k->N, 0, "ddq") < 0 || get_buffer(args[6], &b[5], k->N, 0, "weights") < 0
        || get_buffer(args[7], &b[6], 3, 0, "bounds") < 0)
        return -1;
    *P = nvalues(&b[1]) / PAYLOAD;
    if (*P < 1 || *P * PAYLOAD != nvalues(&b[1])) {
        PyErr_SetString(PyExc_ValueError, "objs: expected 10 values per payload");
        return -1;
    }
    return 0;
}

/* inverse_dynamics(consts, objs (P payloads), q, dq, ddq (T N each), method, weights, bounds (3), out (T P L)) */
static PyObject *py_inverse_dynamics(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[8];
    Model k;
    PyObject *result = NULL;
    int method;
    Py_ssize_t T = 0, P = 0;
    if (open_call(args, nargs, 9, "inverse_dynamics(consts, objs, q, dq, ddq, method, weights, bounds, out)", b, 8,
                  &k) < 0
        || id_arguments(&k, args, b, &method, &T, &P) < 0)
        goto done;
    {
        const Py_ssize_t L = id_layout(&k, method).size;
        if (get_buffer(args[8], &b[7], T * P * L, 1, "out") < 0) goto done;
        int rc = OK;
        const double *q = b[2].view.buf, *dq = b[3].view.buf, *ddq = b[4].view.buf;
        double *out = b[7].view.buf;
        /* the GIL is let go for batches only: a few-microsecond call gains nothing by it and, with another
         * thread runnable, would wait up to the interpreter's switch interval (5 ms) to get it back */
        PyThreadState *save = T * P >= RELEASE_GIL_FROM ? PyEval_SaveThread() : NULL;
        for (Py_ssize_t s = 0; s < T && !rc; s++)
            rc = inverse_dynamics(&k, b[1].view.buf, (int)P, q + s * k.N, dq + s * k.N, ddq + s * k.N, method,
                                  b[5].view.buf, b[6].view.buf, out + s * P * L);
        if (save) PyEval_RestoreThread(save);
        if (rc) { status_error(rc); goto done; }
        result = Py_None;
        Py_INCREF(result);
    }
done:
    release(b, 8);
    return result;
}

/* args[0..2] = m_a, m_b, eps of the capacity calls: two different finite masses, eps >= 0 */
static int get_masses(PyObject *const *args, const char *what, double *m_a, double *m_b, double *eps)
{
    *m_a = PyFloat_AsDouble(args[0]);
    *m_b = PyFloat_AsDouble(args[1]);
    *eps = PyFloat_AsDouble(args[2]);
    if (PyErr_Occurred()) return -1;
    if (!(*m_b != *m_a) || !isfinite(*m_a) || !isfinite(*m_b) || !(*eps >= 0.0)) {
        PyErr_Format(PyExc_ValueError, "%s: two different finite masses and eps >= 0 expected", what);
        return -1;
    }
    return 0;
}

/* capacity_scan(consts, taus, method, dq, m_a, m_b, eps, out): taus = inverse_dynamics' out of T samples at the
 * 2 payloads m_a, m_b; out (8) as capacity_scan above */
static PyObject *py_capacity_scan(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[4];
    Model k;
    PyObject *result = NULL;
    int method;
    Py_ssize_t T = 0;
    if (open_call(args, nargs, 8, "capacity_scan(consts, taus, method, dq, m_a, m_b, eps, out)", b, 4, &k) < 0)
        goto done;
    if (get_int(args[2], 0, METHODS - 1, "method", &method) < 0) goto done;
    double m_a, m_b, eps;
    if (get_masses(args + 4, "capacity_scan", &m_a, &m_b, &eps) < 0) goto done;
    const Py_ssize_t L = id_layout(&k, method).size;
    if (get_buffer(args[3], &b[2], -1, 0, "dq") < 0 || samples(&k, &b[2], "dq", &T) < 0
        || get_buffer(args[1], &b[1], T * 2 * L, 0, "taus") < 0 || get_buffer(args[7], &b[3], CAPACITY_OUT, 1, "out") < 0)
        goto done;
    capacity_scan(&k, T, b[1].view.buf, L, b[2].view.buf, m_a, m_b, eps, b[3].view.buf);
    result = Py_None;
    Py_INCREF(result);
done:
    release(b, 4);
    return result;
}

/* capacity(consts, objs (2 payloads), q, dq, ddq (T N each), method, weights, bounds, m_a, m_b, eps, out (8)):
 * capacity() above; the GIL is let go for batches */
static PyObject *py_capacity(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[8];
    Model k;
    PyObject *result = NULL;
    int method;
    Py_ssize_t T = 0, P = 0;
    if (open_call(args, nargs, 12, "capacity(consts, objs, q, dq, ddq, method, weights, bounds, m_a, m_b, eps, out)", b,
                  8, &k) < 0
        || id_arguments(&k, args, b, &method, &T, &P) < 0)
        goto done;
    double m_a, m_b, eps;
    if (get_masses(args + 8, "capacity", &m_a, &m_b, &eps) < 0) goto done;
    if (P != 2 || method == PARTS) {
        PyErr_SetString(PyExc_ValueError, "capacity: two payloads and a method with torques (not parts) expected");
        goto done;
    }
    if (get_buffer(args[11], &b[7], CAPACITY_OUT, 1, "out") < 0) goto done;
    {
        PyThreadState *save = 2 * T >= RELEASE_GIL_FROM ? PyEval_SaveThread() : NULL;
        int rc = capacity(&k, b[1].view.buf, T, b[2].view.buf, b[3].view.buf, b[4].view.buf, method, b[5].view.buf,
                          b[6].view.buf, m_a, m_b, eps, b[7].view.buf);
        if (save) PyEval_RestoreThread(save);
        if (rc) { status_error(rc); goto done; }
        result = Py_None;
        Py_INCREF(result);
    }
done:
    release(b, 8);
    return result;
}

/* control_step(consts, obj, q, dq, ref_position, ref_rotation, ref_twist, ref_acceleration, settings, method, out
 *              [, warm]) -> status; warm (WARM_SVD r values, zeros at first, owned by one caller) keeps the
 * Jacobians' last singular vectors so the next call's Jacobi SVD starts from them (2-3 sweeps, not 5-8)
 * -> status (0, 5 singular J, 6 singular G^T Q G); settings = [max condition, kp 6, kd 6, bounded's 3, weights N] */
static PyObject *py_control_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[11];
    Model k;
    PyObject *result = NULL;
    int method;
    if (open_call(args, nargs, nargs == 12 ? 12 : 11, "control_step(consts, obj, q, dq, ref_position, ref_rotation, "
                  "ref_twist, ref_acceleration, settings, method, out[, warm])", b, 11, &k) < 0)
        goto done;
    if (get_int(args[9], 0, METHODS - 1, "method", &method) < 0) goto done;
    {
        const Py_ssize_t size = control_layout(&k, method).size;
        if (get_buffer(args[1], &b[1], PAYLOAD, 0, "obj") < 0 || get_buffer(args[2], &b[2], k.N, 0, "q") < 0
            || get_buffer(args[3], &b[3], k.N, 0, "dq") < 0 || get_buffer(args[4], &b[4], 3, 0, "ref_position") < 0
            || get_buffer(args[5], &b[5], 9, 0, "ref_rotation") < 0 || get_buffer(args[6], &b[6], 6, 0, "ref_twist") < 0
            || get_buffer(args[7], &b[7], 6, 0, "ref_acceleration") < 0
            || get_buffer(args[8], &b[8], SET_WEIGHTS + k.N, 0, "settings") < 0 || get_buffer(args[10], &b[9], size, 1, "out") < 0)
            goto done;
        double *warm = NULL;
        if (nargs == 12) {
            if (get_buffer(args[11], &b[10], WARM_SVD * k.r, 1, "warm") < 0) goto done;
            warm = b[10].view.buf;
        }
        int rc;
        /* (keeps the GIL: one sample, microseconds; see inverse_dynamics) */
        rc = control_step(&k, b[1].view.buf, b[2].view.buf, b[3].view.buf, b[4].view.buf, b[5].view.buf, b[6].view.buf,
                          b[7].view.buf, b[8].view.buf, method, b[9].view.buf, warm);
        if (rc == NON_FINITE || rc == SINGULAR_INERTIAL || rc == BAD_SIZES) { status_error(rc); goto done; }
        result = PyLong_FromLong(rc);
    }
done:
    release(b, 11);
    return result;
}

/* condition_number(matrix, rows, cols) -> 2-norm condition number */
static PyObject *py_condition_number(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[1];
    memset(b, 0, sizeof b);
    PyObject *result = NULL;
    int rows, cols;
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "condition_number(matrix, rows, cols)");
        return NULL;
    }
    if (get_int(args[1], 1, MAXN, "rows", &rows) < 0 || get_int(args[2], 1, MAXN, "cols", &cols) < 0) return NULL;
    if ((rows > 6 && cols > 6)) {
        PyErr_SetString(PyExc_ValueError, "condition_number: one side must be <= 6");
        return NULL;
    }
    if (get_buffer(args[0], &b[0], rows * cols, 0, "matrix") == 0)
        result = PyFloat_FromDouble(condition_number(rows, cols, b[0].view.buf, cols));
    release(b, 1);
    return result;
}

/* closed_chain_ik(consts, t (T), pos (T 3), rot (T 9), vel (T 6), acc (T 6), q_start (N), settings (IK_SETTINGS),
 *                 q_out, dq_out, ddq_out (T N each), info (IK_INFO)) -> status (0, or IK_NO_CONVERGENCE,
 *                 IK_UNREACHABLE, SINGULAR_JACOBIAN, NON_FINITE with info's sample, arm and value); csrc/ik.c */
static PyObject *py_closed_chain_ik(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[12];
    Model k;
    PyObject *result = NULL;
    if (open_call(args, nargs, 12, "closed_chain_ik(consts, t, pos, rot, vel, acc, q_start, settings, q_out, dq_out, "
                  "ddq_out, info)", b, 12, &k) < 0)
        goto done;
    if (get_buffer(args[1], &b[1], -1, 0, "t") < 0) goto done;
    {
        const Py_ssize_t T = nvalues(&b[1]);
        if (T < 1) {
            PyErr_SetString(PyExc_ValueError, "t: at least one sample expected");
            goto done;
        }
        if (get_buffer(args[2], &b[2], 3 * T, 0, "pos") < 0 || get_buffer(args[3], &b[3], 9 * T, 0, "rot") < 0
            || get_buffer(args[4], &b[4], 6 * T, 0, "vel") < 0 || get_buffer(args[5], &b[5], 6 * T, 0, "acc") < 0
            || get_buffer(args[6], &b[6], k.N, 0, "q_start") < 0
            || get_buffer(args[7], &b[7], IK_SETTINGS, 0, "settings") < 0
            || get_buffer(args[8], &b[8], T * k.N, 1, "q_out") < 0 || get_buffer(args[9], &b[9], T * k.N, 1, "dq_out") < 0
            || get_buffer(args[10], &b[10], T * k.N, 1, "ddq_out") < 0
            || get_buffer(args[11], &b[11], IK_INFO, 1, "info") < 0)
            goto done;
        const double *set = b[7].view.buf;
        if (!(set[IK_MAX_ITERATIONS] >= 0.0 && set[IK_MAX_ITERATIONS] <= 10000.0) || !(set[IK_TOLERANCE] > 0.0)
            || !(set[IK_DAMPING] >= 0.0) || !(set[IK_MAX_COND] > 1.0)) {
            PyErr_SetString(PyExc_ValueError, "closed_chain_ik: settings out of range (tolerance > 0, 0 <= "
                            "iterations <= 10000, damping >= 0, max condition > 1)");
            goto done;
        }
        int rc;
        PyThreadState *save = T >= RELEASE_GIL_FROM ? PyEval_SaveThread() : NULL;
        rc = closed_chain_ik(&k, T, b[1].view.buf, b[2].view.buf, b[3].view.buf, b[4].view.buf, b[5].view.buf,
                             b[6].view.buf, set, b[8].view.buf, b[9].view.buf, b[10].view.buf, b[11].view.buf);
        if (save) PyEval_RestoreThread(save);
        result = PyLong_FromLong(rc);
    }
done:
    release(b, 12);
    return result;
}

/* reach_pass(envelope (REACH_BLOCKS P n), x_max, x_bar, fixed (P each), delta (P - 1), hint (P; empty: none),
 *            settings (REACH_SETTINGS), active (P - 1 by 8 n: 1 / -1 / 0, updated), x_out (P), sets_out (2 P: lo,
 *            hi), info (REACH_INFO)): one linearisation pass of TOPP-RA, csrc/reachability.c */
static PyObject *py_reach_pass(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[11];
    memset(b, 0, sizeof b);
    PyObject *result = NULL;
    if (nargs != 11) {
        PyErr_SetString(PyExc_TypeError, "expected reach_pass(envelope, x_max, x_bar, fixed, delta, hint, settings, "
                        "active, x_out, sets_out, info)");
        return NULL;
    }
    if (get_buffer(args[0], &b[0], -1, 0, "envelope") < 0 || get_buffer(args[1], &b[1], -1, 0, "x_max") < 0) goto done;
    {
        const Py_ssize_t P = nvalues(&b[1]), S = P - 1, n = P > 1 ? nvalues(&b[0]) / (REACH_BLOCKS * P) : 0;
        if (P < 2 || n < 1 || n > INT_MAX / 8 || n * REACH_BLOCKS * P != nvalues(&b[0])) {
            PyErr_SetString(PyExc_ValueError, "reach_pass: expected >= 2 grid points and REACH_BLOCKS P n envelope values");
            goto done;
        }
        if (get_buffer(args[2], &b[2], P, 0, "x_bar") < 0 || get_buffer(args[3], &b[3], P, 0, "fixed") < 0
            || get_buffer(args[4], &b[4], S, 0, "delta") < 0 || get_buffer(args[5], &b[5], -1, 0, "hint") < 0
            || get_buffer(args[6], &b[6], REACH_SETTINGS, 0, "settings") < 0
            || get_buffer(args[7], &b[7], S * 8 * n, 1, "active") < 0 || get_buffer(args[8], &b[8], P, 1, "x_out") < 0
            || get_buffer(args[9], &b[9], 2 * P, 1, "sets_out") < 0 || get_buffer(args[10], &b[10], REACH_INFO, 1, "info") < 0)
            goto done;
        if (nvalues(&b[5]) != 0 && nvalues(&b[5]) != P) {
            PyErr_SetString(PyExc_ValueError, "hint: expected 0 or P values");
            goto done;
        }
        int rc;
        PyThreadState *save = S >= RELEASE_GIL_FROM ? PyEval_SaveThread() : NULL;
        rc = reach_pass(P, (int)n, b[0].view.buf, b[1].view.buf, b[2].view.buf, b[3].view.buf, b[4].view.buf,
                        nvalues(&b[5]) ? b[5].view.buf : NULL, b[6].view.buf, b[7].view.buf, b[8].view.buf,
                        b[9].view.buf, b[10].view.buf);
        if (save) PyEval_RestoreThread(save);
        if (rc) { status_error(rc); goto done; }
        result = Py_None;
        Py_INCREF(result);
    }
done:
    release(b, 11);
    return result;
}

/* ------------------------------------------------------------------ the layouts, told to Python */

static int put_int(PyObject *d, const char *key, long v)
{
    PyObject *o = PyLong_FromLong(v);
    int rc = o ? PyDict_SetItemString(d, key, o) : -1;
    Py_XDECREF(o);
    return rc;
}

/* name -> (offset, length) of a field present in an output (offset >= 0) */
static int put_field(PyObject *d, const char *key, Py_ssize_t offset, Py_ssize_t length)
{
    if (offset < 0) return 0;
    PyObject *o = Py_BuildValue("(nn)", offset, length);
    int rc = o ? PyDict_SetItemString(d, key, o) : -1;
    Py_XDECREF(o);
    return rc;
}

/* constants() -> {name: value}: the limits, every offset of the packed constants and of the small buffers, and
 * the status and method codes (kernel.h), so the Python side never restates them */
static PyObject *py_constants(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    (void)args;
    if (nargs != 0) {
        PyErr_SetString(PyExc_TypeError, "constants() takes no arguments");
        return NULL;
    }
    static const struct { const char *name; long value; } table[] = {
        {"MAXN", MAXN}, {"MAXR", MAXR}, {"RELEASE_GIL_FROM", RELEASE_GIL_FROM},
        {"HEAD_ARMS", HEAD_ARMS}, {"HEAD_TASK_DIM", HEAD_TASK_DIM}, {"HEAD_ROWS", HEAD_ROWS},
        {"HEAD_GRAVITY", HEAD_GRAVITY}, {"HEADER", HEADER},
        {"ARM_DOF", ARM_DOF}, {"ARM_BASE_P", ARM_BASE_P}, {"ARM_BASE_R", ARM_BASE_R}, {"ARM_TOOL_P", ARM_TOOL_P},
        {"ARM_TOOL_R", ARM_TOOL_R}, {"ARM_GRASP_P", ARM_GRASP_P}, {"ARM_GRASP_R", ARM_GRASP_R}, {"ARM_HEAD", ARM_HEAD},
        {"LINK_ORIGIN_P", LINK_ORIGIN_P}, {"LINK_ORIGIN_R", LINK_ORIGIN_R}, {"LINK_AXIS", LINK_AXIS},
        {"LINK_MASS", LINK_MASS}, {"LINK_COM", LINK_COM}, {"LINK_INERTIA", LINK_INERTIA}, {"LINK_STALL", LINK_STALL},
        {"LINK_NO_LOAD", LINK_NO_LOAD}, {"LINK", LINK},
        {"PAYLOAD_MASS", PAYLOAD_MASS}, {"PAYLOAD_INERTIA", PAYLOAD_INERTIA}, {"PAYLOAD", PAYLOAD},
        {"SET_MAX_COND", SET_MAX_COND}, {"SET_KP", SET_KP}, {"SET_KD", SET_KD}, {"SET_BOUNDS", SET_BOUNDS},
        {"SET_WEIGHTS", SET_WEIGHTS}, {"WARM_SVD", WARM_SVD}, {"OBJECT_STATE", OBJECT_STATE},
        {"PLANT_INFO", PLANT_INFO}, {"CAPACITY_OUT", CAPACITY_OUT},
        {"IK_TOLERANCE", IK_TOLERANCE}, {"IK_MAX_ITERATIONS", IK_MAX_ITERATIONS}, {"IK_DAMPING", IK_DAMPING},
        {"IK_MAX_COND", IK_MAX_COND}, {"IK_SETTINGS", IK_SETTINGS}, {"IK_STATUS", IK_STATUS},
        {"IK_SAMPLE", IK_SAMPLE}, {"IK_ARM", IK_ARM}, {"IK_VALUE", IK_VALUE}, {"IK_ITERATIONS", IK_ITERATIONS},
        {"IK_INFO", IK_INFO},
        {"REACH_END", REACH_END}, {"REACH_START", REACH_START}, {"REACH_CHORD_RATIO", REACH_CHORD_RATIO},
        {"REACH_FLAT", REACH_FLAT}, {"REACH_X_CAP", REACH_X_CAP}, {"REACH_TANGENT_FLOOR", REACH_TANGENT_FLOOR},
        {"REACH_EMPTY_TOLERANCE", REACH_EMPTY_TOLERANCE}, {"REACH_FORWARD_TOLERANCE", REACH_FORWARD_TOLERANCE},
        {"REACH_ROW_TOLERANCE", REACH_ROW_TOLERANCE}, {"REACH_MAX_ROUNDS", REACH_MAX_ROUNDS},
        {"REACH_SETTINGS", REACH_SETTINGS}, {"REACH_FAILED", REACH_FAILED}, {"REACH_ROUNDS", REACH_ROUNDS},
        {"REACH_MET", REACH_MET}, {"REACH_INFO", REACH_INFO}, {"REACH_BLOCKS", REACH_BLOCKS},
        {"OK", OK}, {"SINGULAR_BLOCK", SINGULAR_BLOCK}, {"SINGULAR_SCHUR", SINGULAR_SCHUR}, {"BAD_SIZES", BAD_SIZES},
        {"NON_FINITE", NON_FINITE}, {"SINGULAR_JACOBIAN", SINGULAR_JACOBIAN}, {"SINGULAR_GQG", SINGULAR_GQG},
        {"SINGULAR_INERTIAL", SINGULAR_INERTIAL}, {"NO_MEMORY", NO_MEMORY}, {"IK_NO_CONVERGENCE", IK_NO_CONVERGENCE},
        {"IK_UNREACHABLE", IK_UNREACHABLE},
        {"ZERO_INTERNAL", ZERO_INTERNAL}, {"OPTIMAL", OPTIMAL}, {"ZERO_INTERNAL_INERTIAL", ZERO_INTERNAL_INERTIAL},
        {"PARTS", PARTS}, {"BOUNDED", BOUNDED},
    };
    PyObject *d = PyDict_New();
    if (!d) return NULL;
    for (size_t i = 0; i < sizeof table / sizeof table[0]; i++)
        if (put_int(d, table[i].name, table[i].value) < 0) { Py_DECREF(d); return NULL; }
    return d;
}

/* the fields of inverse_dynamics' output of one sample and payload (model.c: id_layout) into d */
static int put_id_fields(PyObject *d, const Model *k, int method)
{
    const IdLayout l = id_layout(k, method);
    const Py_ssize_t N = k->N, rd = (Py_ssize_t)k->r * k->d, nc = (Py_ssize_t)(k->r - 1) * k->d, dd = k->d;
    if (put_field(d, "tau", l.tau, N) < 0 || put_field(d, "wrenches", l.wrenches, rd) < 0
        || put_field(d, "internal", l.internal, nc) < 0 || put_field(d, "tau0", l.tau0, N) < 0
        || put_field(d, "f0", l.f0, rd) < 0 || put_field(d, "G", l.G, N * nc) < 0 || put_field(d, "V", l.V, rd * nc) < 0
        || put_field(d, "Y", l.Y, dd) < 0 || put_field(d, "acc", l.acc, dd) < 0
        || put_field(d, "feasible", l.feasible, 1) < 0 || put_field(d, "size", 0, l.size) < 0)
        return -1;
    return 0;
}

/* id_layout(consts, method) -> {field: (offset, length)}, "size": (0, values of one sample and payload) */
static PyObject *py_id_layout(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[1];
    Model k;
    int method;
    PyObject *d = NULL;
    if (open_call(args, nargs, 2, "id_layout(consts, method)", b, 1, &k) < 0) goto done;
    if (get_int(args[1], 0, METHODS - 1, "method", &method) < 0) goto done;
    if (!(d = PyDict_New())) goto done;
    if (put_id_fields(d, &k, method) < 0) Py_CLEAR(d);
done:
    release(b, 1);
    return d;
}

/* control_layout(consts, method) -> {field: (offset, length)} of control_step's output: the inverse dynamics'
 * fields, then ddq, acc (commanded), err, pos, rot, vel, cond ([value, arm]); "size": (0, length) */
static PyObject *py_control_layout(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    Buf b[1];
    Model k;
    int method;
    PyObject *d = NULL, *id = NULL;
    if (open_call(args, nargs, 2, "control_layout(consts, method)", b, 1, &k) < 0) goto done;
    if (get_int(args[1], 0, METHODS - 1, "method", &method) < 0) goto done;
    if (method == PARTS) {
        PyErr_SetString(PyExc_ValueError, "control_layout: the control step has no parts output");
        goto done;
    }
    const ControlLayout c = control_layout(&k, method);
    if (!(d = PyDict_New()) || !(id = PyDict_New()) || put_id_fields(id, &k, method) < 0
        || PyDict_SetItemString(d, "id", id) < 0 || put_field(d, "ddq", c.ddq, k.N) < 0
        || put_field(d, "acc", c.acc, 6) < 0 || put_field(d, "err", c.err, 6) < 0 || put_field(d, "pos", c.pos, 3) < 0
        || put_field(d, "rot", c.rot, 9) < 0 || put_field(d, "vel", c.vel, 6) < 0 || put_field(d, "cond", c.cond, 2) < 0
        || put_field(d, "size", 0, c.size) < 0)
        Py_CLEAR(d);
done:
    Py_XDECREF(id);
    release(b, 1);
    return d;
}

#define METHOD(name, doc) {#name, (PyCFunction)(void (*)(void))py_##name, METH_FASTCALL, doc}

static PyMethodDef methods[] = {
    METHOD(arm_terms, "arm_terms(consts, arm, q, dq, out): I_m, Re_m, J, Jdot qdot, end-effector pose and twist"),
    METHOD(forward_dynamics, "forward_dynamics(consts, obj, q, dq, tau, ddq_out, wrenches_out)"),
    METHOD(rk4_step, "rk4_step(consts, obj, q, dq, tau, h, q_out, dq_out) -> violation of the new state"),
    METHOD(plant_step, "plant_step(consts, obj, q, dq, tau, h, trigger, tolerance, q_out, dq_out, info): RK4 step, "
                       "projection when the violation exceeds trigger, the new state's largest rate and object state"),
    METHOD(violation, "violation(consts, q, dq) -> disagreement of the arms on the object's pose, and Lambda dq"),
    METHOD(project, "project(consts, obj, q, dq, tolerance, q_out, dq_out) -> True when the loop closed"),
    METHOD(loop_error, "loop_error(consts, q) -> largest loop-closure residual over the task rows"),
    METHOD(object_state, "object_state(consts, q, dq, out): object position, rotation and twist through arm 1"),
    METHOD(inverse_dynamics,
           "inverse_dynamics(consts, objs, q, dq, ddq, method, weights, bounds, out): T samples, P payloads"),
    METHOD(capacity, "capacity(consts, objs, q, dq, ddq, method, weights, bounds, m_a, m_b, eps, out): the inverse "
                     "dynamics at two payloads and their closed-form DLCC bounds, sample by sample"),
    METHOD(capacity_scan, "capacity_scan(consts, taus, method, dq, m_a, m_b, eps, out): closed-form DLCC of "
                          "the torques at two payloads"),
    METHOD(control_step, "control_step(consts, obj, q, dq, ref_position, ref_rotation, ref_twist, ref_acceleration, "
                         "settings, method, out) -> status"),
    METHOD(condition_number, "condition_number(matrix, rows, cols) -> 2-norm condition number"),
    METHOD(closed_chain_ik, "closed_chain_ik(consts, t, pos, rot, vel, acc, q_start, settings, q_out, dq_out, ddq_out, "
                            "info) -> status: the joint motion of an object path, loop closed"),
    METHOD(reach_pass, "reach_pass(envelope, x_max, x_bar, fixed, delta, hint, settings, active, x_out, sets_out, "
                       "info): one linearisation pass of the time-optimal timing of a path (TOPP-RA)"),
    METHOD(constants, "constants() -> {name: value}: limits, offsets of the packed constants and small buffers, codes"),
    METHOD(id_layout, "id_layout(consts, method) -> {field: (offset, length)} of one sample's inverse dynamics"),
    METHOD(control_layout, "control_layout(consts, method) -> {field: (offset, length)} of control_step's output"),
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_chain_kernel",
    "The compiled closed-chain kernel of every system (see coop_dynamics.kernel).",
    -1, methods, NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__chain_kernel(void) { return PyModule_Create(&module); }
